"""Several alignment_node instances on one domain: /diagnostics statuses named by each node's fully
qualified name; two nodes publishing into one namespace are warned about; a bad --params-file is one
line on stderr and exit status 2, not a traceback."""

from __future__ import annotations

import subprocess

import pytest

rclpy = pytest.importorskip("rclpy")

from harness import NodeProcess, RosSession, module_command, pick_domain, ros_env, wait_until  # noqa: E402

pytestmark = pytest.mark.ros
DOMAIN = pick_domain("test_node_instances")
NODE = "dov_align_ros.ros.alignment_node:main"


def _statuses(diags) -> dict[str, tuple[int, str, str]]:
    from dov_align_ros.ros.diagnostics import level_value

    out = {}
    for arr in diags:
        for st in arr.status:
            out[st.name] = (level_value(st.level), st.message, st.hardware_id)
    return out


def test_status_names_unique_and_twins_warned(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile

    s = RosSession(DOMAIN, "test_node_instances")
    diags = s.collect(DiagnosticArray, "/diagnostics", QoSProfile(depth=100))
    specs = [("a", ["-r", "__ns:=/r1"]), ("b", ["-r", "__ns:=/r2"]),
             ("c", ["-r", "__ns:=/r2", "-r", "__node:=alignment_node_twin"])]
    nodes = [NodeProcess(module_command(NODE, args), ros_env(DOMAIN), tmp_path / f"{n}.log", "alignment_node")
             for n, args in specs]
    try:
        names = {"/r1/alignment_node", "/r2/alignment_node", "/r2/alignment_node_twin"}

        def warned() -> bool:
            st = _statuses(list(diags))
            return names <= set(st) and "publishers on alignment/dov" in st["/r2/alignment_node"][1]
        assert wait_until(warned, 60.0), (_statuses(list(diags)), [n.output() for n in nodes])
        st = _statuses(list(diags))
        assert len({st[n][2] for n in names}) == 3  # hardware_id unique too
        assert "publishers on alignment/dov" not in st["/r1/alignment_node"][1]
    finally:
        for n in nodes:
            n.stop()
        s.close()


@pytest.mark.parametrize("content", [None, "/**:\n  ros__parameters: [1, 2\n"])
def test_bad_params_file_is_one_line_and_exit_2(tmp_path, content):
    path = tmp_path / "params.yaml"
    if content is not None:
        path.write_text(content)
    proc = subprocess.run(module_command(NODE, ["--params-file", str(path)]), env=ros_env(DOMAIN),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and "alignment_node: error: cannot start" in proc.stderr
