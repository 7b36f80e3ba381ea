"""`tb3_driver.serial.probe` against the emulated OpenCR, and through `swarm doctor`."""

from __future__ import annotations

import time

import pytest

from tb3_driver.base import DriverError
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
