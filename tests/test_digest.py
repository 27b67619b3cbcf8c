"""armctl.digest: a file's sha256 equals hashlib's of its bytes, mapped or read in blocks
(empty, shorter than a block, an exact number of blocks, one byte over; a pipe)."""

from __future__ import annotations

import hashlib
import os
import threading

import pytest

from armctl.digest import sha256_file


@pytest.mark.parametrize("size", [0, 1, 1000, 4096, 4097, 3 * 4096])
def test_sha256_file_equals_hashlib_of_the_bytes(tmp_path, size) -> None:
    data = bytes((i * 31 + 7) % 251 for i in range(size))
    p = tmp_path / "f.bin"
    p.write_bytes(data)
    assert sha256_file(p, block=4096) == hashlib.sha256(data).hexdigest()
    assert sha256_file(str(p)) == hashlib.sha256(data).hexdigest()


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="a named pipe")
def test_a_pipe_is_read_in_blocks(tmp_path) -> None:
    data = bytes(range(256)) * 100  # 25,600 bytes: six blocks of 4096 and a part
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)

    def feed() -> None:
        with open(fifo, "wb") as w:
            w.write(data)

    t = threading.Thread(target=feed)
    t.start()
    try:
        assert sha256_file(fifo, block=4096) == hashlib.sha256(data).hexdigest()
    finally:
        t.join(5)
