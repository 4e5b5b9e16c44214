"""QoS shared by the nodes (DESIGN §5); topic names live in :mod:`macn_nav.events`."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def latched_qos(depth: int = 10) -> QoSProfile:
    """Reliable, transient local: a late joiner still gets the last ``depth`` messages."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def command_qos() -> QoSProfile:
    """``cmd_vel``: reliable, depth 1 (only the newest command matters)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


DECISION_DEPTH = 1000
"""History of ``macn/decision`` on both ends (reliable, volatile). A reliable keep-last writer
overwrites samples a reader has not acknowledged once its history is full: with depth 10, a
recorder starved of CPU for 0.2 s at 5x real time (50 decisions/s) lost decisions, and every
gap ends what can be learned or replayed of the episode. 1000 is 20 s of them (~0.3 MB)."""
