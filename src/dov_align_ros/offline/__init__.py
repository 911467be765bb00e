"""Rosbag2 tools of ``dov-align``: message construction (:mod:`.messages`), writing (:mod:`.writer`),
reading and topic discovery (:mod:`.reader`), offline replay through the alignment pipeline
(:mod:`.replay`), its summary and JSON (:mod:`.report`), figures (:mod:`.plots`) and live playback
with rclpy (:mod:`.play`). Only :mod:`.play` imports rclpy.
"""

from ..core.errors import BagError, UsageError

__all__ = ["BagError", "UsageError"]
