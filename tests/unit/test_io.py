"""Atomic writer: file modes follow the umask, stale temporary files are recognised by name (issue 12)."""

from __future__ import annotations

import hashlib
import os
import stat

import pytest

from verify.common.io import remove_stale_temps, temp_name_pattern, write_atomic


@pytest.mark.parametrize(("umask", "mode"), [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664), (0o000, 0o666)])
def test_written_files_get_0666_less_the_umask(tmp_path, umask, mode):
    # what open(path, "w") gives a new file; mkstemp would force 0600 whatever the umask
    old = os.umask(umask)
    try:
        write_atomic(tmp_path / "t.csv", b"x\n")
        plain = tmp_path / "plain"
        plain.write_bytes(b"")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "t.csv").stat().st_mode) == mode
    assert stat.S_IMODE(plain.stat().st_mode) == mode  # the reference: the OS's own rule


def test_rewrite_replaces_content_and_leaves_no_temp(tmp_path):
    p = tmp_path / "sub" / "t.csv"
    write_atomic(p, b"old\n")
    digest = write_atomic(p, b"new\n")
    assert p.read_bytes() == b"new\n"
    assert digest == hashlib.sha256(b"new\n").hexdigest()
    assert sorted(os.listdir(p.parent)) == ["t.csv"]


def test_stale_temps_are_recognised_by_our_pattern_only(tmp_path):
    ours = [".modes.csv.abcdefgh.tmp", ".modes.csv.0a1b2c3d.tmp", ".modes.csv.a_b1c2d3.tmp"]
    not_ours = [
        "modes.csv",                     # the target itself
        ".modes.csv.tmp",                # no random part
        ".modes.csv.ABCDEFGH.tmp",       # upper case: not a name we make
        ".modes.csv.abcdefghi.tmp",      # 9 characters
        ".other.csv.abcdefgh.tmp",       # another target's temp (a concurrent stage)
        "modes.csv.abcdefgh.tmp",        # not hidden
        ".modes.csv.abcdefgh.tmp.bak",
    ]
    for n in ours + not_ours:
        (tmp_path / n).write_bytes(b"")
    removed = remove_stale_temps([tmp_path / "modes.csv", tmp_path / "absent_dir" / "x.csv"])
    assert sorted(p.name for p in removed) == sorted(ours)
    assert sorted(os.listdir(tmp_path)) == sorted(not_ours)


def test_the_pattern_matches_the_names_write_atomic_makes(tmp_path, monkeypatch):
    seen = []
    real_replace = os.replace

    def spy(src, dst):
        seen.append(os.path.basename(src))
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", spy)
    for _ in range(20):
        write_atomic(tmp_path / "fig.png", b"\x89PNG")
    assert len(seen) == 20
    assert all(temp_name_pattern("fig.png").fullmatch(n) for n in seen), seen
