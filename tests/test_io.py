"""Atomic file output (leap._io): whole-or-nothing replacement, plain-file permissions, no litter."""

from __future__ import annotations

import json
import os
import stat

import pytest

from leap._io import atomic_output, truncate_jsonl, write_text_atomic


def test_atomic_output_replaces_whole_with_umask_permissions(tmp_path):
    """The new content appears under the destination with 0o666 less the umask (not mkstemp's 0o600),
    and no temporary file is left in the directory; missing parent directories are created."""
    dest = tmp_path / "sub" / "table.md"
    old = os.umask(0o022)
    try:
        write_text_atomic(dest, "first\n")
        write_text_atomic(dest, "second\n")
    finally:
        os.umask(old)
    assert dest.read_text() == "second\n"
    assert stat.S_IMODE(dest.stat().st_mode) == 0o644
    assert [p.name for p in dest.parent.iterdir()] == ["table.md"]


def test_atomic_output_keeps_the_old_file_on_failure(tmp_path):
    """An exception inside the block leaves the destination as it was and removes the temporary file."""
    dest = tmp_path / "ckpt.pt"
    dest.write_bytes(b"good")
    with pytest.raises(RuntimeError, match="disk full"):
        with atomic_output(dest, suffix=".tmp.pt") as tmp:
            assert tmp.parent == tmp_path and tmp.name.endswith(".tmp.pt")
            tmp.write_bytes(b"half")
            raise RuntimeError("disk full")
    assert dest.read_bytes() == b"good"
    assert [p.name for p in tmp_path.iterdir()] == ["ckpt.pt"]


def test_truncate_jsonl_drops_records_past_the_resume_point(tmp_path):
    """Lines whose key exceeds `last` go (atomically, others kept in order); a missing file stays
    missing; a line without the key is an error naming the file and line."""
    log = tmp_path / "train_log.jsonl"
    assert truncate_jsonl(log, "iteration", 3) == 0 and not log.exists()
    log.write_text("".join(json.dumps({"iteration": i, "x": i * 0.5}) + "\n" for i in (1, 2, 3, 4, 5)) + "\n")
    assert truncate_jsonl(log, "iteration", 3) == 2
    assert [json.loads(x)["iteration"] for x in log.read_text().splitlines()] == [1, 2, 3]
    before = log.stat().st_mtime_ns
    assert truncate_jsonl(log, "iteration", 3) == 0 and log.stat().st_mtime_ns == before  # untouched
    assert truncate_jsonl(log, "iteration", 0) == 3 and log.read_text() == ""
    log.write_text('{"iteration": 1}\n{"step": 2}\n')
    with pytest.raises(ValueError, match="line 2: expected a JSON object with a numeric 'iteration'"):
        truncate_jsonl(log, "iteration", 0)
    assert log.read_text() == '{"iteration": 1}\n{"step": 2}\n'
