"""core.files: atomic writes leave no partial file and give the file the mode any new
file gets (the umask), not mkstemp's private 0600; TOML errors name the file."""

import os
import stat

import pytest

from aspace_jax.core.files import atomic_folder, atomic_write, current_umask, read_toml


@pytest.fixture
def umask():
    old = os.umask(0o022)
    yield lambda m: os.umask(m)
    os.umask(old)


@pytest.mark.parametrize("mask,mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_atomic_write_honours_the_umask(tmp_path, umask, mask, mode):
    umask(mask)
    assert current_umask() == mask and current_umask() == mask  # reading it keeps it
    atomic_write(tmp_path / "a.txt", lambda fh: fh.write("x"), binary=False)
    assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == mode
    assert (tmp_path / "a.txt").read_text() == "x"
    with open(tmp_path / "plain.txt", "w") as fh:  # what any other new file gets
        fh.write("y")
    assert stat.S_IMODE((tmp_path / "plain.txt").stat().st_mode) == mode


def test_atomic_folder_files_keep_the_umask_mode(tmp_path, umask):
    umask(0o022)
    with atomic_folder(tmp_path / "out") as tmp:
        atomic_write(tmp / "r.json", lambda fh: fh.write(b"{}"))
    assert stat.S_IMODE((tmp_path / "out" / "r.json").stat().st_mode) == 0o644
    assert stat.S_IMODE((tmp_path / "out").stat().st_mode) == 0o755
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no temporary folder left


def test_read_toml_names_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="x.toml: no such config file"):
        read_toml(tmp_path / "x.toml")
    (tmp_path / "bad.toml").write_text("a = [")
    with pytest.raises(ValueError, match="bad.toml"):
        read_toml(tmp_path / "bad.toml")
