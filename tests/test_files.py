import pytest

from tsgrasp.files import read_json_object, resolve_inside


def test_resolve_inside_accepts_names_below_the_root(tmp_path):
    (tmp_path / "a").mkdir()
    assert resolve_inside(tmp_path, "a/../a/b.png", "x.json") == (tmp_path / "a" / "b.png").resolve()


@pytest.mark.parametrize("name, message", [("../b.png", "resolves outside"), ("/etc/passwd", "absolute path"),
                                           ("", "expected a file name"), (None, "expected a file name")])
def test_resolve_inside_refuses_escapes(tmp_path, name, message):
    with pytest.raises(ValueError, match=rf"x.json: .*{message}"):
        resolve_inside(tmp_path, name, "x.json")


def test_read_json_object_names_the_file(tmp_path):
    path = tmp_path / "m.json"
    path.write_text("[1, 2]")
    with pytest.raises(ValueError, match=r"m.json: expected a thing \(a JSON object\), got list"):
        read_json_object(path, "a thing")
    with pytest.raises(ValueError, match=r"nope.json: missing; expected a thing"):
        read_json_object(tmp_path / "nope.json", "a thing")
