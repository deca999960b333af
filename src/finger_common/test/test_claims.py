"""A simulator's claim on its state topic: certain on this machine, gone with its process."""
import os
import signal
import subprocess
import sys
import time

import pytest

from finger_common import claims


@pytest.fixture(autouse=True)
def own_claims_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))


def test_a_claim_is_held_until_released_and_named_to_the_next_one():
    assert claims.holder(7, "/finger/state") is None
    first = claims.Claim(7, "/finger/state", "/finger/finger_sim")
    said = claims.holder(7, "/finger/state")
    assert said.startswith(f"/finger/state is already published by /finger/finger_sim on this machine "
                           f"(pid {os.getpid()}, started "), said
    with pytest.raises(claims.TopicTaken, match=r"^/finger/state is already published by /finger/finger_sim"):
        claims.Claim(7, "/finger/state", "/finger/finger_sim")
    # another domain and another namespace are other runs
    claims.Claim(8, "/finger/state", "/finger/finger_sim").release()
    claims.Claim(7, "/f2/state", "/f2/finger_sim").release()
    first.release()
    assert claims.holder(7, "/finger/state") is None
    claims.Claim(7, "/finger/state", "/finger/finger_sim").release()


def test_asking_who_holds_a_claim_never_takes_it_from_a_simulator_starting_then():
    """holder() takes a shared lock for a moment; a claim made at that moment waits it out."""
    claims.Claim(7, "/finger/state", "a").release()
    ends = time.monotonic() + 0.5
    asker = subprocess.Popen([sys.executable, "-c", f"""
import time
from finger_common import claims
while time.monotonic() < {ends}:
    claims.holder(7, "/finger/state")
"""], env=os.environ)
    try:
        taken = 0
        while time.monotonic() < ends:
            claims.Claim(7, "/finger/state", "b").release()
            taken += 1
        assert taken > 10
    finally:
        asker.wait(timeout=30)


def test_a_killed_holder_leaves_no_claim_behind():
    holder = subprocess.Popen([sys.executable, "-c", """
import sys, time
from finger_common import claims
c = claims.Claim(7, "/finger/state", "/finger/finger_sim")
print("held", flush=True)
time.sleep(60)
"""], env=os.environ, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        assert f"(pid {holder.pid}, " in claims.holder(7, "/finger/state")
        os.kill(holder.pid, signal.SIGKILL)
        holder.wait(timeout=30)
        assert claims.holder(7, "/finger/state") is None
        claims.Claim(7, "/finger/state", "/finger/finger_sim").release()
    finally:
        holder.kill()
        holder.wait(timeout=30)
        holder.stdout.close()


def test_a_claim_for_the_root_namespace_and_odd_names_stays_one_file_in_the_folder(tmp_path):
    for topic in ("/state", "/a/b/c/state", "/x y/state"):
        claims.Claim(3, topic, "n").release()
    files = sorted(p.name for p in (tmp_path / "finger-claims").iterdir())
    assert files == ["domain3%2Fa%2Fb%2Fc%2Fstate.lock", "domain3%2Fstate.lock", "domain3%2Fx%20y%2Fstate.lock"]
