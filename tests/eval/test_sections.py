from tsgrasp.eval.sections import matched_section


def test_matched_section_appears_only_when_a_method_sees_another_share_of_positives():
    def results(cgn_rate: float) -> dict:
        methods = {"tsgrasp-4": {"ap": 0.55, "ap_matched": 0.55, "positive_rate": 0.02},
                   "contact-graspnet": {"ap": 0.64, "ap_matched": 0.59, "positive_rate": cgn_rate}}
        boot = {"matched_ap_ci95": {"tsgrasp-4": [0.53, 0.57], "contact-graspnet": [0.56, 0.62]},
                "matched_ratio_ci95": {"tsgrasp-4/contact-graspnet": [0.90, 0.97]}}
        return {"positive_rate": 0.02, "methods": methods, "ap_bootstrap": boot}

    text = "\n".join(matched_section(results(0.0265)))
    assert "| contact-graspnet | 0.0265 | 0.6400 | 0.5900 | 0.560–0.620 |" in text
    assert "| tsgrasp-4 / contact-graspnet | 0.932 | 0.900–0.970 |" in text
    assert matched_section(results(0.02)) == []
    empty = results(0.0)  # no positive among its scored points: the report says so instead of printing nan
    empty["methods"]["contact-graspnet"].update(ap=float("nan"), ap_matched=float("nan"))
    empty["ap_bootstrap"]["matched_ratio_ci95"]["tsgrasp-4/contact-graspnet"] = [float("nan")] * 2
    text = "\n".join(matched_section(empty))
    assert "nan" not in text and "n/a (no positives at its scored points)" in text
