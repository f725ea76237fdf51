"""PARAM_REQUEST_LIST downloads, streamed at PX4's bounded rate, one per link.

As ``src/modules/mavlink/mavlink_parameters.cpp`` (PX4 v1.16.0; the same in v1.17.0) of each
MAVLink instance: a request starts with the ``_HASH_CHECK`` PARAM_VALUE (CRC-32 of the listed
values, :meth:`.ParamStore.hash_check`), then every listed parameter in index order; a request
while one runs restarts it at index 0 without the hash ("a restart should skip the hash check
on the ground"). ``MavlinkParametersManager::send`` sends at most 20 per pass of the MAVLink
main loop on UDP (3 on a serial radio), and that loop sleeps at least ``MAVLINK_MIN_INTERVAL``
1.5 ms per pass (``mavlink_main.cpp``/``mavlink_main.h``; SITL's links run at 4 MB/s, so the
minimum holds): here 20 per 1.5 ms of simulation time, at most 20 per pass of the event loop.
A v1.16 list (974 frames with the hash) takes about 73 ms of simulation time.
"""

from __future__ import annotations

import asyncio
import logging
from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink

from sim_bridge.px4emu.params import ParamStore

log = logging.getLogger(__name__)

BURST = 20
"""PARAM_VALUEs per MAVLink loop pass on UDP (``max_num_to_send``)."""
PASS_S = 0.0015
"""The MAVLink main loop's shortest pass (``MAVLINK_MIN_INTERVAL`` 1500 µs), simulation s."""
_HASH = -1


class ParamLink(Protocol):
    """Where a list goes: a link with a name and a send."""

    name: str

    def send(self, msg: mavlink.MAVLink_message) -> None:
        """Queue ``msg`` on the link."""
        ...


class ParamLists:
    """The running downloads of one vehicle, by link name (see the module docstring).

    Args:
        params: the vehicle's parameters.
        speed_factor: K, simulation s per wall s (a pass of 1.5 ms sim is 1.5 / K wall ms).
    """

    def __init__(self, params: ParamStore, speed_factor: float = 1.0) -> None:
        self._params = params
        self._wall_pass_s = PASS_S / speed_factor
        self._next: dict[str, int] = {}
        self._tasks: set[asyncio.Task[None]] = set()

    @property
    def active(self) -> int:
        """Downloads running now."""
        return len(self._next)

    def request(self, link: ParamLink) -> None:
        """PARAM_REQUEST_LIST received on ``link``: start (or restart) its download. Without a
        running event loop the whole list is sent at once."""
        if link.name in self._next:
            self._next[link.name] = 0  # restart: no hash
            return
        self._next[link.name] = _HASH
        try:
            loop = asyncio.get_running_loop()
        except RuntimeError:
            while self._send_one(link):
                pass
            return
        task = loop.create_task(self._stream(link), name=f"param list {link.name}")
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    def close(self) -> None:
        """Cancel every download."""
        for task in list(self._tasks):
            task.cancel()
        self._next.clear()

    async def _stream(self, link: ParamLink) -> None:
        try:
            while True:
                for _ in range(BURST):
                    if not self._send_one(link):
                        return
                await asyncio.sleep(self._wall_pass_s)
        except Exception as exc:  # a closed link ends the download, never the vehicle
            log.warning("parameter list on %s ended: %s", link.name, exc)
        finally:
            self._next.pop(link.name, None)

    def _send_one(self, link: ParamLink) -> bool:
        """Send the next PARAM_VALUE of ``link``'s download; False when it is done."""
        i = self._next.get(link.name)
        if i is None:
            return False
        params = self._params
        if i == _HASH:
            link.send(params.hash_msg())
            self._next[link.name] = 0
            return True
        name = params.name_at(i)
        if name is None:
            self._next.pop(link.name, None)
            return False
        link.send(params.param_value_msg(name))
        self._next[link.name] = i + 1
        return True
