"""written_whole: the file appears whole or not at all."""

import pytest

from pile_retrieval.models.files import written_whole


def test_a_file_is_renamed_over_the_old_one_only_when_its_writing_ends(tmp_path):
    path = tmp_path / "cache.npz"
    path.write_text("old")
    with written_whole(path, ".npz") as tmp:
        assert tmp.parent == tmp_path and tmp.name.endswith(".npz") and tmp != path
        tmp.write_text("new")
        assert path.read_text() == "old"  # not yet
    assert path.read_text() == "new"
    with pytest.raises(RuntimeError), written_whole(path) as tmp:
        tmp.write_text("half")
        raise RuntimeError("the writer failed")
    assert path.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache.npz"]  # no temp file left
