from pathlib import Path

import pytest

from zsb_replay.atomic import atomic_output
from zsb_replay.errors import EXIT_OUTPUT, OutputError


def _leftovers(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir() if p.name.endswith(".tmp"))


def test_writes_and_renames(tmp_path: Path):
    target = tmp_path / "out.bin"
    with atomic_output(target) as tmp:
        assert tmp.parent == tmp_path
        assert tmp.name.startswith(".out.bin.")
        tmp.write_bytes(b"data")
        assert not target.exists()
    assert target.read_bytes() == b"data"
    assert _leftovers(tmp_path) == []


def test_refuses_existing_without_force(tmp_path: Path):
    target = tmp_path / "out.bin"
    target.write_bytes(b"old")
    with (
        pytest.raises(OutputError, match="exists; pass --force") as info,
        atomic_output(target) as tmp,
    ):
        tmp.write_bytes(b"new")  # pragma: no cover
    assert info.value.exit_code == EXIT_OUTPUT
    assert target.read_bytes() == b"old"
    with atomic_output(target, force=True) as tmp:
        tmp.write_bytes(b"new")
    assert target.read_bytes() == b"new"


def test_failure_leaves_nothing(tmp_path: Path):
    target = tmp_path / "out.bin"
    with pytest.raises(KeyboardInterrupt), atomic_output(target) as tmp:
        tmp.write_bytes(b"partial")
        raise KeyboardInterrupt
    assert not target.exists()
    assert _leftovers(tmp_path) == []


def test_bag_directory_output_replaced_with_force(tmp_path: Path):
    target = tmp_path / "bag"
    target.mkdir()
    (target / "metadata.yaml").write_text("old")
    with atomic_output(target, force=True, directory=True) as tmp:
        tmp.mkdir()
        (tmp / "new.txt").write_text("new")
    assert sorted(p.name for p in target.iterdir()) == ["new.txt"]


@pytest.mark.parametrize("directory", [False, True])
def test_user_directory_is_never_replaced_even_with_force(tmp_path: Path, directory: bool):
    target = tmp_path / "photos"
    target.mkdir()
    (target / "old.txt").write_text("old")
    with (
        pytest.raises(OutputError, match="is a directory"),
        atomic_output(target, force=True, directory=directory) as tmp,
    ):
        tmp.mkdir()  # pragma: no cover
    assert (target / "old.txt").read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["photos"]


def test_missing_directory(tmp_path: Path):
    with (
        pytest.raises(OutputError, match="does not exist"),
        atomic_output(tmp_path / "no" / "out.bin"),
    ):
        pass  # pragma: no cover
