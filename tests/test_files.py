import numpy as np
import pytest

from services.common.files import write_whole


def test_write_whole_replaces_the_file(tmp_path):
    path = tmp_path / "cache.npy"
    write_whole(path, lambda tmp: np.save(tmp, np.arange(3)))
    write_whole(path, lambda tmp: np.save(tmp, np.arange(5)))
    assert np.load(path).tolist() == [0, 1, 2, 3, 4]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache.npy"]  # np.save added no second suffix


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temp(tmp_path):
    path = tmp_path / "boxes.json"
    path.write_text("old")

    def half_write(tmp):
        tmp.write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_whole(path, half_write)
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["boxes.json"]
