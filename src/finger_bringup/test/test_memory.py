"""The nodes' fixed mmap threshold: set on glibc, left to the user where they set it themselves."""
import ctypes
import os
import platform
import subprocess
import sys

import pytest

from finger_common.memory import fix_mmap_threshold

GLIBC = sys.platform.startswith("linux") and platform.libc_ver()[0] == "glibc"


@pytest.mark.skipif(not GLIBC, reason="mallopt is glibc's")
def test_a_large_freed_block_no_longer_raises_the_threshold():
    """With the threshold fixed, a block above it is mmapped even after a larger one was freed
    (glibc's dynamic threshold would have moved up to 8 MiB and served it from the heap)."""
    code = (
        "import ctypes, numpy as np\n"
        "from finger_common.memory import fix_mmap_threshold\n"
        "class M(ctypes.Structure): _fields_ = [(n, ctypes.c_size_t) for n in "
        "('arena','ordblks','smblks','hblks','hblkhd','usmblks','fsmblks','uordblks','fordblks','keepcost')]\n"
        "libc = ctypes.CDLL(None); libc.mallinfo2.restype = M\n"
        "import sys; fixed = sys.argv[1] == 'fixed'\n"
        "assert fix_mmap_threshold() if fixed else True\n"
        "big = np.ones(1 << 20); del big\n"  # 8 MiB, mmapped, freed
        "keep = [np.ones(1 << 15) for _ in range(8)]\n"  # 256 KiB each
        "print(libc.mallinfo2().hblks)\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "MALLOC_MMAP_THRESHOLD_"}
    fixed, default = (int(subprocess.run([sys.executable, "-c", code, mode], env=env, capture_output=True, text=True,
                                         check=True).stdout) for mode in ("fixed", "default"))
    assert fixed >= 8 > default


@pytest.mark.skipif(not GLIBC, reason="mallopt is glibc's")
def test_it_is_set_on_glibc_and_left_alone_where_the_user_set_it(monkeypatch):
    assert fix_mmap_threshold() is True
    monkeypatch.setenv("MALLOC_MMAP_THRESHOLD_", "131072")
    assert fix_mmap_threshold() is False
    assert ctypes.CDLL(None).mallopt  # glibc indeed
