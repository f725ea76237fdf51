"""Byte transports to PX4: a TCP server PX4 SITL connects to, or a serial port for HITL.

PX4 SITL is the TCP *client*: ``ROMFS/px4fmu_common/init.d-posix/px4-rc.simulator`` runs
``simulator_mavlink start -c $((4560+px4_instance))`` (``-h $PX4_SIM_HOSTNAME <port>`` or
``-t $PX4_SIM_HOST_ADDR <port>`` for a simulator on another host), and
``SimulatorMavlink::run`` retries ``connect()`` every 0.5 ms until the simulator listens. So
instance i listens on 4560+i (loopback by default) and serves one PX4 at a time; when PX4 goes
away it listens again.

HITL: PX4 on a flight controller talks MAVLink over its USB port (``/dev/ttyACM0``), opened
here with pyserial at the given baud rate (USB CDC ignores it; a TELEM UART needs it).
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import socket


class SimLinkError(OSError):
    """A transport to PX4 could not be opened; the message says what to do."""

    def __str__(self) -> str:
        return str(self.args[-1])


class PortInUseError(SimLinkError):
    """The TCP port an instance must listen on is taken."""

    def __init__(self, host: str, port: int) -> None:
        super().__init__(
            errno.EADDRINUSE,
            f"TCP port {host}:{port} (PX4 simulator link) is already in use — is another "
            f"simulator (Gazebo, jMAVSim, a second 'evade sim --px4') running?",
        )
        self.host, self.port = host, port


class SerialDeviceError(SimLinkError):
    """The HITL serial device is missing or cannot be opened."""


class StreamLink:
    """A connected byte stream (TCP socket or serial port) with timed reads.

    ``recv`` returns b"" on timeout and raises :class:`ConnectionError` when the peer closed.
    """

    def __init__(self, fileno: int, read, write, close, name: str) -> None:
        self._fd = fileno
        self._read, self._write, self._close = read, write, close
        self.name = name
        self.closed = False

    def fileno(self) -> int:
        return self._fd

    def recv(self, timeout: float) -> bytes:
        """Bytes available within ``timeout`` s (b"" if none)."""
        ready, _, _ = select.select([self._fd], [], [], max(0.0, timeout))
        if not ready:
            return b""
        data = self._read()
        if not data:
            self.closed = True
            raise ConnectionError(f"{self.name}: peer closed the link")
        return data

    def send(self, data: bytes) -> None:
        self._write(data)

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            with contextlib.suppress(OSError):
                self._close()


class TcpListener:
    """Listens on ``host:port`` for PX4 SITL (one connection at a time).

    Raises:
        PortInUseError: the port is taken.
    """

    def __init__(self, host: str, port: int) -> None:
        self.host, self.port = host, port
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # TIME_WAIT after PX4 exits
        try:
            sock.bind((host, port))
        except OSError as exc:
            sock.close()
            if exc.errno == errno.EADDRINUSE:
                raise PortInUseError(host, port) from None
            msg = f"cannot listen on {host}:{port}: {exc.strerror}"
            raise SimLinkError(exc.errno, msg) from None
        sock.listen(1)
        self.port = sock.getsockname()[1]
        self._sock = sock

    def accept(self, timeout: float) -> StreamLink | None:
        """The next PX4 connection, or None after ``timeout`` s."""
        ready, _, _ = select.select([self._sock], [], [], timeout)
        if not ready:
            return None
        conn, addr = self._sock.accept()
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # as PX4 sets on its side
        return StreamLink(
            conn.fileno(),
            lambda: conn.recv(65536),
            conn.sendall,
            conn.close,
            f"PX4 at {addr[0]}:{addr[1]}",
        )

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._sock.close()


def open_serial(device: str, baud: int) -> StreamLink:
    """The HITL link on a serial device.

    Raises:
        SerialDeviceError: the device does not exist or cannot be opened (with the fix).
    """
    if not os.path.exists(device):
        raise SerialDeviceError(
            errno.ENOENT,
            f"serial device {device} does not exist — is the flight controller plugged in "
            f"(see 'ls /dev/ttyACM* /dev/ttyUSB*'), and is QGroundControl not holding it?",
        )
    try:
        import serial  # pyserial, a pymavlink dependency
    except ImportError:  # pragma: no cover - pymavlink pulls it in
        raise SerialDeviceError(errno.ENOPKG, "HITL needs pyserial: pip install pyserial") from None
    try:
        port = serial.Serial(device, baudrate=baud, timeout=0, write_timeout=1.0)
    except (OSError, serial.SerialException) as exc:
        raise SerialDeviceError(
            errno.EIO,
            f"cannot open serial device {device} at {baud} baud: {exc} — check permissions "
            f"(the 'dialout' group) and that no other program has it open",
        ) from None
    return StreamLink(
        port.fileno(),
        lambda: port.read(port.in_waiting or 1),
        port.write,
        port.close,
        f"serial {device}",
    )
