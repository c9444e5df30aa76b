"""The parameters several nodes share, as schemas (cdam_common.schema): the real-time profile
(`timing.Realtime`, declared with the nodes' defaults `REALTIME`), the loop statistics file, and
a managed node's `autostart`. ROS-free, so the offline tools can name them too (`params.NODE_ONLY`).
"""

from __future__ import annotations

from dataclasses import dataclass

from cdam_common.schema import check, param
from cdam_common.timing import Realtime

# The real-time profile is on by default, as ros2_control's controller_manager has it: SCHED_FIFO
# 50 for the loop, the process's memory locked, and the PM QoS request that keeps CPUs out of
# deep idle states. Each is tried at start; a refusal is one warning naming the missing right and
# how to grant it, and the node runs on (docs/realtime.md).
REALTIME = Realtime(thread_priority=50, lock_memory=True, cpu_dma_latency=0)


@dataclass(frozen=True)
class StatsParameters:
    """Where a real-time node writes its loop statistics on shutdown (`timing.LoopStats.write`)."""

    stats_file: str = param("", "write loop statistics (JSON) here on shutdown ('': no)")
    stats_seconds: float = param(0.0, "...over the last this many seconds (0: all)", lo=0.0, hi=1e6)

    def __post_init__(self) -> None:
        check(self)


@dataclass(frozen=True)
class ManagedParameters:
    """A managed (lifecycle) node's start."""

    autostart: bool = param(
        True, "configure and activate at start, as `ros2 run` expects (false: wait for the lifecycle)"
    )

    def __post_init__(self) -> None:
        check(self)
