"""``dov-align``'s exit status is the one its --help documents: 0 valid, 3 invalid result, 2 bad usage or
unreadable input (every DovAlignError, a file that cannot be read or written), 1 internal error."""

from __future__ import annotations

import re

import pytest

from dov_align_ros.core.cdr import CdrError
from dov_align_ros.core.errors import BagError
from dov_align_ros.offline import cli
from support import run_cli


def _replay_help() -> str:
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    return " ".join(sub.choices["replay"].format_help().split())


def test_help_documents_the_exit_statuses():
    text = _replay_help()
    m = re.search(r"Exit status: (.*?)\.", text + ".")
    assert m, text
    documented = {int(code): what for code, what in re.findall(r"(\d+) ([^,]+)", m.group(1))}
    assert documented[0].startswith("valid") and documented[cli.EXIT_INVALID].startswith("ran to the end")
    assert documented[cli.EXIT_USAGE].startswith("bad usage or unreadable input")
    assert documented[cli.EXIT_INTERNAL].startswith("internal error")
    assert (cli.EXIT_USAGE, cli.EXIT_INTERNAL, cli.EXIT_INVALID) == (2, 1, 3)


@pytest.mark.parametrize(("exc", "status", "needle"), [
    (RuntimeError("boom"), 1, "internal error: RuntimeError: boom"),
    (KeyError("k"), 1, "internal error: KeyError"),
    (BagError("bag x cannot be read"), 2, "bag x cannot be read"),
    (CdrError("not an Imu"), 2, "not an Imu"),
    (PermissionError(13, "Permission denied", "/x/out.json"), 2, "Permission denied (/x/out.json)"),
])
def test_exit_status_by_kind_of_failure(monkeypatch, exc, status, needle):
    def fail(args):
        raise exc

    monkeypatch.delenv("DOV_ALIGN_DEBUG", raising=False)
    monkeypatch.setattr(cli, "_run_replay", fail)
    proc = run_cli("replay", "/nonexistent/bag")
    assert proc.returncode == status, (proc.returncode, proc.stderr)
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("dov-align: error: ") and needle in lines[0], proc.stderr


def test_debug_lets_an_internal_error_through(monkeypatch):
    def fail(args):
        raise RuntimeError("boom")

    monkeypatch.setenv("DOV_ALIGN_DEBUG", "1")
    monkeypatch.setattr(cli, "_run_replay", fail)
    with pytest.raises(RuntimeError, match="boom"):
        cli.main(["replay", "/nonexistent/bag"])
