"""MAVSDK underneath a vehicle link: opening a ``System`` (through the link router, or MAVSDK's
own socket with ``--no-router``), MAVSDK's log routing, retried calls and a session that
destroys every plugin before the ``Mavsdk`` object (MAVSDK 4.x's rule)."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable, Callable
from typing import Any, TypeVar

from groundstation.link_types import LinkError, LinkSettings

T = TypeVar("T")
log = logging.getLogger("evade.mavsdk")


_ROUTED = False


def route_mavsdk_logs() -> None:
    """Send MAVSDK's own log lines to the ``evade.mavsdk`` logger instead of stdout (once)."""
    global _ROUTED
    if _ROUTED:
        return
    import mavsdk

    levels = {0: logging.DEBUG, 1: logging.INFO, 2: logging.WARNING, 3: logging.ERROR}

    def handler(level: Any, message: str, file: str | None, line: int) -> bool:
        log.log(levels.get(int(level.value), logging.INFO), "%s", message)
        return True

    mavsdk.log_subscribe(handler)
    _ROUTED = True


async def open_system(s: LinkSettings, where: str) -> tuple[Any, Any]:
    """A MAVSDK instance (ground-station component) and the first autopilot on its link.

    With ``s.via`` (the link router's endpoint, :mod:`groundstation.router_client`) MAVSDK
    connects there and the router owns ``s.url`` (partner latch, signing, tlog); without it
    MAVSDK opens ``s.url`` itself, which takes any local sender, and a tlog or signing is
    refused (MAVSDK 4.1 can do neither; they are the router's). LinkError, naming ``where``, if
    the URL cannot be opened or no autopilot appears within ``s.connect_timeout`` wall seconds;
    the instance is destroyed then.
    """
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    route_mavsdk_logs()
    url, hint = s.url, "is the emulator, PX4 SITL or the Pixhawk sending to this port?"
    if s.via is not None:
        url, hint = s.via, "through the link router: is the vehicle sending to its port?"
    elif s.tlog is not None or s.signing is not None:
        what = "a tlog" if s.tlog is not None else "MAVLink signing"
        raise LinkError(f"{where}: {what} needs the link router (not --no-router)")
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        await sdk.add_any_connection(url)
    except Exception as exc:  # the binding raises its own error types
        sdk.destroy()
        raise LinkError(f"{where}: cannot open the connection ({exc})") from None
    system = await sdk.first_autopilot(timeout_s=s.connect_timeout)
    if system is None:
        sdk.destroy()
        raise LinkError(f"{where}: no autopilot appeared within {s.connect_timeout:g} s ({hint})")
    return sdk, system


async def retry_call(s: LinkSettings, where: str, what: str, call: Callable[[], Awaitable[T]]) -> T:
    """``call()`` with ``s.command_timeout`` wall s per try, ``s.retries`` retries and an
    exponential backoff from ``s.backoff`` s; a :class:`LinkError` naming ``what`` at the end.
    The one retry loop of both link kinds (:class:`VehicleLink`, :class:`SystemSession`)."""
    last: Exception | None = None
    for attempt in range(s.retries + 1):
        try:
            async with asyncio.timeout(s.command_timeout):
                return await call()
        except TimeoutError:
            last = TimeoutError(f"no answer within {s.command_timeout:g} s")
        except Exception as exc:  # ActionError, MissionRawError, OffboardError, ParamError, ...
            last = exc
        if attempt < s.retries:
            await asyncio.sleep(s.backoff * 2**attempt)
    raise LinkError(f"{where}: {what} failed after {s.retries + 1} tries: {last}")


class SystemSession:
    """The first autopilot on one URL through its own MAVSDK instance, without the checks of
    :meth:`VehicleLink.connect` — for tools that *report* the vehicle type, autopilot and sysid
    instead of refusing (``evade preflight``). Plugins made by :meth:`plugin` are destroyed
    before the Mavsdk object on exit::

        async with SystemSession(settings) as session:
            params = session.plugin(ParamAsync)
    """

    def __init__(self, settings: LinkSettings) -> None:
        self.settings = settings
        self.system: Any = None
        self._sdk: Any = None
        self._plugins: list[Any] = []

    def where(self) -> str:
        s = self.settings
        return f"vehicle {s.name} ({s.url}{' via the link router' if s.via else ''})"

    async def __aenter__(self) -> SystemSession:
        self._sdk, self.system = await open_system(self.settings, self.where())
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()

    async def check_sysid(self) -> None:
        """LinkError unless the autopilot has the configured sysid."""
        sysid = await self.system.get_system_id()
        if sysid != self.settings.sysid:
            raise LinkError(
                f"{self.where()}: found sysid {sysid}, configured {self.settings.sysid}"
            )

    async def retry(self, what: str, call: Callable[[], Awaitable[T]]) -> T:
        """``call()`` with the settings' timeout and retries; LinkError naming ``what``."""
        return await retry_call(self.settings, self.where(), what, call)

    def plugin(self, cls: Callable[[Any], T]) -> T:
        """A MAVSDK plugin of this system, destroyed with the session."""
        p = cls(self.system)
        self._plugins.append(p)
        return p

    def close(self) -> None:
        """Destroy the plugins (newest first), then the Mavsdk object."""
        for p in reversed(self._plugins):
            p.destroy()
        self._plugins = []
        if self._sdk is not None:
            self._sdk.destroy()
            self._sdk = None
