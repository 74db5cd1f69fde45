"""MAVLink frames over a byte stream (a serial line), for the HIL link's datagram interface.

A serial line carries a stream, not datagrams. :class:`FrameSplitter` cuts it into whole
MAVLink 2 frames with pymavlink's own parser (robust parsing: garbage between frames is
skipped, a frame with a bad CRC comes out as its bytes, for the codec to count as a bad frame),
and :class:`SerialTransport` offers the ``send(bytes)`` / ``recv(timeout_s) -> bytes | None``
the HIL link's transports have (:class:`sim.engine.hil.UdpLink`), one "datagram" being every
whole frame that has arrived (the codec parses each such chunk on its own, as a datagram).

``serial:PATH:BAUD`` names a line (:func:`parse_serial`): PATH a device (``/dev/ttyUSB0``, a
pty), BAUD its rate in bit/s.
"""

from __future__ import annotations

import time

from telemetry.dialect import thetad_hil as dialect64


class LinkLost(ConnectionError):
    """The serial line failed (unplugged, a read or write that did not complete): the run
    cannot go on over it."""


def parse_serial(text: str) -> tuple[str, int]:
    """(path, baud) of ``serial:PATH:BAUD``.

    Raises
    ------
    ValueError
        Naming the text when it is not one.
    """
    head, _, rest = text.partition(":")
    path, _, baud = rest.rpartition(":")
    if head != "serial" or not path or not baud.isdigit() or not 0 < int(baud) <= 20_000_000:
        raise ValueError(f"--link {text!r}: expected serial:PATH:BAUD (BAUD in bit/s)")
    return path, int(baud)


class FrameSplitter:
    """Whole MAVLink frames out of a byte stream, in order (the dialect's ids and CRC extras:
    ``dialect`` the generated module, thetad's float64 one by default)."""

    def __init__(self, dialect=dialect64) -> None:
        self._parser = dialect.MAVLink(None)
        self._parser.robust_parsing = True

    def feed(self, data: bytes) -> list[bytes]:
        """The frames ``data`` completes (what is left of a frame waits for the next bytes)."""
        out = []
        for msg in self._parser.parse_buffer(bytes(data)) or []:
            if msg.get_type() == "BAD_DATA":
                out.append(bytes(msg.data))
            else:
                out.append(bytes(msg.get_msgbuf()))
        return out


class SerialTransport:
    """A serial line as the HIL link's transport (module docstring)."""

    def __init__(self, path: str, baud: int, dialect=dialect64) -> None:
        import serial

        try:
            self._port = serial.Serial(path, baudrate=int(baud), timeout=0, write_timeout=1.0)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise ValueError(f"--link serial:{path}:{baud}: cannot open it ({exc})") from None
        self._split = FrameSplitter(dialect)
        self._ready: list[bytes] = []
        #: what the transport was named (for messages)
        self.name = f"serial:{path}:{baud}"

    def send(self, data: bytes) -> None:
        """Write ``data``; :class:`LinkLost` when the line fails (or does not take it in 1 s)."""
        import serial

        try:
            self._port.write(data)
        except (serial.SerialException, OSError) as exc:
            raise LinkLost(f"{self.name}: the line failed on a write ({exc})") from None

    def recv(self, timeout_s: float) -> bytes | None:
        """Every whole frame arrived within ``timeout_s`` as one chunk (None: none did);
        :class:`LinkLost` when the line fails."""
        import serial

        try:
            return self._recv(timeout_s)
        except (serial.SerialException, OSError) as exc:
            raise LinkLost(f"{self.name}: the line failed on a read ({exc})") from None

    def _recv(self, timeout_s: float) -> bytes | None:
        deadline = time.monotonic() + max(timeout_s, 0.0)
        while not self._ready:
            waiting = self._port.in_waiting
            if waiting:
                self._ready += self._split.feed(self._port.read(waiting))
                continue
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self._port.timeout = min(left, 0.05)        # block for the next byte, not spin
            first = self._port.read(1)
            self._port.timeout = 0
            if first:
                self._ready += self._split.feed(first + self._port.read(self._port.in_waiting))
        chunk, self._ready = b"".join(self._ready), []
        return chunk

    def close(self) -> None:
        try:
            self._port.close()
        except (OSError, ValueError):        # a line already gone: nothing left to close
            pass
