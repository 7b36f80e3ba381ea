"""The OpenCR's serial port for the `serial` back end: an exclusive open and Dynamixel
Protocol 2.0 transactions with retries, through `dynamixel-sdk`.

Used by the driver's worker thread only: the SDK is blocking and not thread-safe.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import termios
import time

from dynamixel_sdk import COMM_SUCCESS, PacketHandler, PortHandler

from tb3_driver.base import DriverError
from tb3_driver.opencr import BAUDRATE, DEVICE_ID, PROTOCOL_VERSION

log = logging.getLogger(__name__)


class LinkError(Exception):
    """A transaction failed after every retry; the text names it and the last reason."""


class Link:
    """The SDK's port and packet handler, with retries. Used by the worker thread only."""

    def __init__(self, port: str, retries: int) -> None:
        self.name = port
        self.retries = retries
        self.port = PortHandler(port)
        self.packet = PacketHandler(PROTOCOL_VERSION)
        self.retried = 0
        self.transactions = 0
        self.last_failure = ""
        self._lock_fd: int | None = None
        self._open = False

    def open(self) -> None:
        try:
            fd = os.open(self.name, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except FileNotFoundError:
            raise DriverError(
                f"serial port {self.name} does not exist: is the OpenCR plugged in and "
                "powered? (docs/robots.md: the udev rule gives it a stable name)"
            ) from None
        except PermissionError:
            raise DriverError(
                f"no permission to open {self.name}: add the user to the dialout group "
                "(sudo usermod -aG dialout $USER, then log in again)"
            ) from None
        except OSError as exc:
            raise DriverError(f"cannot open {self.name}: {exc.strerror}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise DriverError(
                f"{self.name} is owned by another process (another driver or "
                f"turtlebot3_node?); only one may use the OpenCR: see `fuser {self.name}`"
            ) from None
        self._lock_fd = fd
        try:
            opened = self.port.openPort()
            if opened and self.port.getBaudRate() != BAUDRATE:
                opened = self.port.setBaudRate(BAUDRATE)
        except Exception as exc:  # pyserial raises SerialException and OSError subclasses
            self.close()
            raise DriverError(f"cannot open {self.name}: {exc}") from None
        if not opened:
            self.close()
            raise DriverError(f"cannot open {self.name} at {BAUDRATE} baud")
        self._open = True
        try:
            fcntl.ioctl(self.port.ser.fileno(), termios.TIOCEXCL)
        except OSError as exc:
            log.warning("%s: cannot set TIOCEXCL (%s); relying on the lock", self.name, exc)

    @property
    def is_open(self) -> bool:
        return self._open

    def close(self) -> None:
        if self._open:
            with contextlib.suppress(Exception):
                fcntl.ioctl(self.port.ser.fileno(), termios.TIOCNXCL)
            with contextlib.suppress(Exception):
                self.port.closePort()
            self._open = False
        if self._lock_fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._lock_fd)
            self._lock_fd = None

    def _drain(self) -> None:
        # A reply that comes late would otherwise be taken, by the SDK, as the reply to the
        # retry (it matches only the ID): give it a moment to arrive, then discard it.
        time.sleep(0.005)
        with contextlib.suppress(Exception):
            self.port.clearPort()

    def _reason(self, result: int, error: int) -> str:
        if result != COMM_SUCCESS:
            return str(self.packet.getTxRxResult(result))
        return str(self.packet.getRxPacketError(error))

    def read(self, addr: int, length: int, what: str, retries: int | None = None) -> bytes:
        reason = ""
        attempts = 1 + (self.retries if retries is None else retries)
        for attempt in range(attempts):
            self.transactions += 1
            if attempt:
                self.retried += 1
                self._drain()
            data, result, error = self.packet.readTxRx(self.port, DEVICE_ID, addr, length)
            if result == COMM_SUCCESS and error == 0 and len(data) == length:
                return bytes(data)
            reason = (
                self._reason(result, error)
                if result != COMM_SUCCESS or error
                else f"{len(data)} of {length} bytes"
            )
            self.last_failure = f"reading {what}: {reason}"
            log.warning(
                "%s: %s (attempt %d of %d)", self.name, self.last_failure, attempt + 1, attempts
            )
        raise LinkError(f"reading {what} failed {attempts} times: {reason}")

    def write(self, addr: int, data: bytes, what: str, retries: int | None = None) -> None:
        reason = ""
        attempts = 1 + (self.retries if retries is None else retries)
        for attempt in range(attempts):
            self.transactions += 1
            if attempt:
                self.retried += 1
                self._drain()
            result, error = self.packet.writeTxRx(self.port, DEVICE_ID, addr, len(data), list(data))
            if result == COMM_SUCCESS and error == 0:
                return
            reason = self._reason(result, error)
            self.last_failure = f"writing {what}: {reason}"
            log.warning(
                "%s: %s (attempt %d of %d)", self.name, self.last_failure, attempt + 1, attempts
            )
        raise LinkError(f"writing {what} failed {attempts} times: {reason}")
