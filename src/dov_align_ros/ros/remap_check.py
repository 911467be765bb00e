"""Start-up check: does the input follow the node's remappings?

The IMU and turntable subscriptions live on a companion node ``<name>_input`` (:mod:`.input_pump`). A
global remapping (``-r imu/data_raw:=/x``) and the namespace reach it; a node-specific one
(``-r alignment_node:imu/data_raw:=/x``) names the node and does not. Left alone the node would wait
on the old topic forever ("waiting for imu/data_raw"), so such a remapping is refused at start-up in one
line that says what to write instead.

The check resolves each input topic on the node and on a short-lived probe node named as the companion
(the same construction, so it sees exactly the remappings the companion will see); in the
``callbacks`` input mode the subscriptions are the node's own and every remapping is followed.
"""

from __future__ import annotations

__all__ = ["unfollowed_remap_text", "unfollowed_remaps"]


def unfollowed_remaps(node, topics: tuple[str, ...], input_name: str) -> list[tuple[str, str, str]]:
    """``[(topic, resolved on the node, resolved on the input companion)]`` where they differ."""
    import rclpy

    probe = rclpy.create_node(input_name, namespace=node.get_namespace(), context=node.context,
                              cli_args=["--ros-args", "-r", f"__node:={input_name}"],
                              start_parameter_services=False, enable_rosout=False)
    try:
        out = []
        for topic in topics:
            mine, theirs = node.resolve_topic_name(topic), probe.resolve_topic_name(topic)
            if mine != theirs:
                out.append((topic, mine, theirs))
        return out
    finally:
        probe.destroy_node()


def unfollowed_remap_text(found: list[tuple[str, str, str]], node_name: str) -> str:
    """One line: which remapping the input cannot follow and the global form that it does follow."""
    parts = [f"{topic} -> {mine} (the input would stay on {theirs})" for topic, mine, theirs in found]
    fix = " ".join(f"-r {topic}:={mine}" for topic, mine, _ in found)
    return (f"node-specific remapping not followed by the input node {node_name}_input: " + "; ".join(parts)
            + f"; remap globally instead: --ros-args {fix}")
