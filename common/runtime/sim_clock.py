"""The shared sim clock of a distributed run (an I/O-side object; the pure core never reads it).

Sim time is ``(wall() - epoch_wall) * time_scale``. The authority announces ``epoch_wall`` and
``time_scale`` in RunStart; every process on one machine shares ``time.time()``, so they all agree on
``now()`` without exchanging clock messages. The shells ask this object for time (as rclpy code asks
its clock under ``use_sim_time``) and :meth:`SimClock.sleep_until` is the one place that sleeps.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable


class SimClock:
    """Scaled wall clock: one wall second is ``time_scale`` sim seconds.

    Args:
        epoch_wall: wall time (``wall()`` units, seconds) at which sim time is 0.
        time_scale: sim seconds per wall second, finite and > 0.
        wall: the wall clock; ``time.time`` by default (shared by all processes of a machine).

    Raises:
        ValueError: a non-finite epoch or a non-finite or non-positive scale.
    """

    __slots__ = ("_epoch", "_scale", "_wall")

    def __init__(self, epoch_wall: float, time_scale: float, wall: Callable[[], float] = time.time) -> None:
        if not math.isfinite(epoch_wall):
            raise ValueError(f"common/clock.py: epoch_wall must be finite, got {epoch_wall!r}")
        if not math.isfinite(time_scale) or time_scale <= 0:
            raise ValueError(f"common/clock.py: time_scale must be finite and > 0, got {time_scale!r}")
        self._epoch = float(epoch_wall)
        self._scale = float(time_scale)
        self._wall = wall

    @property
    def epoch_wall(self) -> float:
        return self._epoch

    @property
    def time_scale(self) -> float:
        return self._scale

    def now(self) -> float:
        """Current sim time in seconds (negative before the epoch)."""
        return (self._wall() - self._epoch) * self._scale

    def wall_at(self, sim_t: float) -> float:
        """The wall time at which sim time reaches ``sim_t``."""
        return self._epoch + sim_t / self._scale

    def wall_delay_until(self, sim_t: float) -> float:
        """Wall seconds from now until sim time ``sim_t``; 0 if it has passed."""
        return max(0.0, self.wall_at(sim_t) - self._wall())

    async def sleep_until(self, sim_t: float) -> None:
        """Sleep until sim time ``sim_t`` has come (``wall_delay_until(sim_t) == 0``).

        asyncio timers run on the monotonic clock and may fire a hair early relative to ``wall()``,
        so the remaining delay is re-checked after waking; the loop ends after one or two rounds.
        """
        delay = self.wall_delay_until(sim_t)
        while delay > 0.0:
            await asyncio.sleep(delay)
            delay = self.wall_delay_until(sim_t)

    async def sleep(self, sim_seconds: float) -> None:
        """Sleep for ``sim_seconds`` of sim time (0 or negative: yield once)."""
        if sim_seconds <= 0:
            await asyncio.sleep(0)
            return
        await self.sleep_until(self.now() + sim_seconds)

    def __repr__(self) -> str:
        return f"SimClock(epoch_wall={self._epoch!r}, time_scale={self._scale!r})"
