"""`tb3_driver.serial.probe` against the emulated OpenCR, and through `swarm doctor`."""

from __future__ import annotations

import time

import pytest

from swarm.checks import CheckContext
from tb3_driver.base import DriverError
from tb3_driver.checks import serial_checks
from tb3_driver.emulator import OpenCREmulator, OpenCRModel
from tb3_driver.serial import probe

pytestmark = pytest.mark.integration


def test_probe_reads_model_and_firmware() -> None:
    with OpenCREmulator(OpenCRModel(time.monotonic())) as emulator:
        info = probe({"port": emulator.path})
    assert info.firmware_version == 5
    assert "Burger" in info.model


def test_probe_names_an_unsupported_firmware() -> None:
    with (
        OpenCREmulator(OpenCRModel(time.monotonic(), firmware_version=3)) as emulator,
        pytest.raises(DriverError, match="firmware version 3"),
    ):
        probe({"port": emulator.path})


def test_probe_of_a_missing_port() -> None:
    with pytest.raises(DriverError, match="does not exist"):
        probe({"port": "/dev/does-not-exist-tty"})


def test_the_serial_back_ends_checks_read_the_firmware() -> None:
    """What `swarm doctor` reports for a serial robot: the port, then the probe's answer."""
    with OpenCREmulator(OpenCRModel(time.monotonic())) as emulator:
        found = serial_checks(CheckContext("tb3_1", "serial", {"port": emulator.path}))
    by_name = {c.name: c for c in found}
    assert by_name["serial port"].status == "OK", found
    assert by_name["firmware"].status == "OK", found
    assert "firmware version 5" in by_name["firmware"].detail
