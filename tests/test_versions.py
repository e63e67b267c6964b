"""Package records beside data sets and reports."""


from tsgrasp.versions import made_with, version_changes


def test_versions_name_what_changed():
    now = made_with()
    assert now["python"] and now["numpy"] and now["torch"]
    assert version_changes(now, now) == []
    assert version_changes({"numpy": "1.0", "h5py": "3"}, {"numpy": "2.0", "h5py": "3"}) == ["numpy 1.0 -> 2.0"]
