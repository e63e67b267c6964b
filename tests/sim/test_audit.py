import json

import pytest

from tsgrasp.cli import main
from tsgrasp.sim.audit import AuditConfig, audit_markdown, family_of, run_audit

pytest.importorskip("mujoco")


def test_family_of_reads_the_id_prefix():
    assert family_of("mug_0_00012") == "mug"
    assert family_of("urdf_017") == "urdf"
    assert family_of("scan42") == "mesh"


def test_the_audit_runs_on_two_objects(tiny_dataset):
    seen = []
    result = run_audit(AuditConfig(data=tiny_dataset.out, objects=2, grasps=3, scenes=1, workers=1),
                       lambda stage, done, total: seen.append((done, total)))
    alone = result["alone"]["all"]
    assert result["config"]["objects"] == 2
    assert alone["positives"] + alone["negatives"] > 0
    assert alone["positives"] <= 2 * 3 and alone["negatives"] <= 2 * 3
    assert 0.0 <= alone["positive_success"] <= 1.0 and 0.0 <= alone["negative_success"] <= 1.0
    assert sum(alone["outcomes"].values()) == alone["positives"] + alone["negatives"]
    assert result["scenes"]["all"]["positives"] + result["scenes"]["all"]["negatives"] > 0
    assert seen and seen[-1][0] == seen[-1][1]
    assert "| all |" in audit_markdown(result)


def test_tsgrasp_audit_writes_its_report(tiny_dataset, tmp_path):
    main(["audit", "--data", str(tiny_dataset.out), "--objects", "1", "--grasps", "2", "--scenes", "0",
          "--workers", "1", "--out", str(tmp_path / "audit")])
    result = json.loads((tmp_path / "audit" / "audit.json").read_text())
    assert result["scenes"] == {}
    assert (tmp_path / "audit" / "audit.md").read_text().startswith("# Label audit")


def test_an_empty_directory_is_refused_with_its_name(tmp_path):
    with pytest.raises(ValueError, match="objects"):
        run_audit(AuditConfig(data=tmp_path))
