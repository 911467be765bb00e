"""ROS domain ids of the suite and the scripts: every one within Linux's 0-101, the tests in blocks the
caller chooses (or the first free one), one id per module that starts ROS, the demo outside the
tests' blocks. No ROS is started here."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import harness
from harness import DOMAIN_BLOCK, DOMAIN_SLOTS, SAFE_BASES, TEST_DOMAIN_MAX

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
LINUX_MAX = 101  # ROS 2's safe domain ids on Linux: 0-101 (DDS ports below the ephemeral range)


def test_blocks_are_disjoint_and_within_the_test_range():
    assert len(set(DOMAIN_SLOTS)) == DOMAIN_BLOCK
    ids = [b + k for b in SAFE_BASES for k in range(DOMAIN_BLOCK)]
    assert len(ids) == len(set(ids)), "two safe bases share a domain"
    assert min(ids) >= 0 and max(ids) <= TEST_DOMAIN_MAX < LINUX_MAX
    assert len(SAFE_BASES) >= 4  # several helpers or developers side by side


def test_every_module_picks_its_own_slot():
    """Each ``pick_domain("...")`` in test/ and bench/ names a slot of DOMAIN_SLOTS, no slot is shared by
    two files, and no test or script sets a domain id by hand."""
    users: dict[str, set[str]] = {}
    for path in sorted([*HERE.glob("*.py"), *(REPO / "bench").glob("*.py")]):
        if path.name in ("harness.py", Path(__file__).name):
            continue
        text = path.read_text()
        for slot in re.findall(r"pick_domain\(\s*\"([^\"]+)\"\s*\)", text):
            assert slot in DOMAIN_SLOTS, f"{path.name}: pick_domain({slot!r}): not in harness.DOMAIN_SLOTS"
            users.setdefault(slot, set()).add(path.name)
        assert not re.search(r"pick_domain\(\s*\d", text), f"{path.name}: pick_domain takes a slot name"
        by_hand = (re.search(r"ROS_DOMAIN_ID[\"'\]]*\s*=\s*(str\()?[\"']?\d", text)
                   or re.search(r"ROS_DOMAIN_ID[\"']\s*,\s*[\"']?\d", text))
        assert not by_hand, f"{path.name} sets a domain id by hand: {by_hand.group(0)}"
    shared = {s: u for s, u in users.items() if len(u) > 1 and s != "session"}
    assert not shared, shared


def test_demo_domain_is_outside_the_test_blocks():
    text = (REPO / "scripts" / "demo.sh").read_text()
    m = re.search(r"ROS_DOMAIN_ID:-\$\(\( \(\$\$ % (\d+)\) \+ (\d+) \)\)", text)
    assert m, "scripts/demo.sh picks its ROS_DOMAIN_ID as $(( ($$ % N) + BASE ))"
    n, base = int(m.group(1)), int(m.group(2))
    assert TEST_DOMAIN_MAX < base and base + n - 1 <= LINUX_MAX


def _base_in_child(env_base: str | None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("DOV_ALIGN_TEST_DOMAIN")}
    if env_base is not None:
        env[harness.BASE_ENV] = env_base
    code = "import harness; print(harness.domain_base(), harness.pick_domain('test_node_sim'))"
    return subprocess.run([sys.executable, "-c", code], cwd=HERE, env=env, capture_output=True, text=True,
                          timeout=60)


def test_a_second_run_takes_another_block_and_a_held_base_is_refused():
    mine = harness.domain_base()  # this session holds its block (conftest took it)
    other = _base_in_child(None)
    assert other.returncode == 0, other.stderr
    base, sim = (int(v) for v in other.stdout.split())
    assert base in SAFE_BASES and base != mine and sim == base + DOMAIN_SLOTS.index("test_node_sim")
    held = _base_in_child(str(mine))
    assert held.returncode != 0 and "held by another test run" in held.stderr, held.stderr


@pytest.mark.parametrize("value, why", [("200", "leaves the test domains"), ("abc", "not an integer"),
                                        (str(TEST_DOMAIN_MAX), "leaves the test domains")])
def test_a_base_outside_the_range_is_refused(value, why):
    r = _base_in_child(value)
    assert r.returncode != 0 and why in r.stderr, r.stderr


def test_children_of_the_session_use_its_block():
    """What the tests start inherits the block (and ROS_DOMAIN_ID = its session slot), without
    claiming it again."""
    code = "import os, harness; print(harness.domain_base(), os.environ['ROS_DOMAIN_ID'])"
    r = subprocess.run([sys.executable, "-c", code], cwd=HERE, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == [str(harness.domain_base())] * 2
    assert os.environ["ROS_DOMAIN_ID"] == str(harness.pick_domain("session"))
