"""The kernel cache keeps the folders of the latest source versions only."""

import os

from qlambda import _cache


def test_prune_keeps_the_latest_imported_kernel_folders_and_nothing_else_is_touched(tmp_path):
    folders = [tmp_path / f"kernels-{i:016x}" for i in range(7)]
    for age, folder in enumerate(folders):  # folders[0] the oldest
        (folder / "index").mkdir(parents=True)
        os.utime(folder, (1e9 + age, 1e9 + age))
    other = tmp_path / "figure2-cache"
    other.mkdir()
    current = folders[0]  # the oldest, now imported again

    _cache.prune(current, kept=3)

    left = sorted(p.name for p in tmp_path.iterdir())
    expected = sorted([current.name, folders[6].name, folders[5].name, other.name])
    assert left == expected, f"after pruning to 3: {left}, expected {expected}"


def test_prune_creates_the_folder_of_a_new_source_version(tmp_path):
    folder = tmp_path / "__pycache__" / "kernels-new"
    _cache.prune(folder)
    assert folder.is_dir(), "the new version's kernel folder was not created"
