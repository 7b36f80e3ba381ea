"""The serial back end's options, its registration, and the `swarm drive` helpers."""

from __future__ import annotations

import pytest

from tb3_driver.base import DriverError, Telemetry, load_driver
from tb3_driver.cli import describe_start, driver_options, format_telemetry
from tb3_driver.serial import SerialDriver, SerialSettings, create


def test_defaults() -> None:
    s = SerialSettings.from_options({})
    assert s.port == "/dev/ttyACM0"
    assert s.heartbeat_hz >= 10.0 and s.telemetry_hz == 20.0 and s.retries >= 1
    assert not s.allow_any_firmware


def test_options_are_typed() -> None:
    s = SerialSettings.from_options({"port": "/dev/ttyUSB3", "heartbeat_hz": 25, "retries": 2})
    assert (s.port, s.heartbeat_hz, s.retries) == ("/dev/ttyUSB3", 25.0, 2)


@pytest.mark.parametrize(
    ("options", "words"),
    [
        ({"namespace": "tb3_1"}, "unknown option"),
        ({"heartbeat_hz": 5}, "at least 10"),
        ({"retries": "3"}, "must be int"),
        ({"retries": True}, "must be int"),
        ({"allow_any_firmware": 1}, "must be bool"),
        ({"port": ""}, "must not be empty"),
        ({"telemetry_hz": 1000}, "telemetry_hz"),
    ],
)
def test_bad_options_are_clear_errors(options: dict[str, object], words: str) -> None:
    with pytest.raises(DriverError, match=words):
        SerialSettings.from_options(options)


def test_registered_under_its_entry_point() -> None:
    assert load_driver("serial") is create
    driver = create("tb3_1", {"port": "/dev/null"}, None)
    assert isinstance(driver, SerialDriver) and driver.name == "serial"
    assert not driver.telemetry().connected


def test_send_before_start_does_not_block_or_raise() -> None:
    driver = create("tb3_1", {}, None)
    for _ in range(1000):
        driver.send(0.5, 9.0)
    assert driver.clamped == 1000


def test_driver_options_passes_only_what_was_given() -> None:
    assert driver_options(None, None, None, None) == {}
    assert driver_options("/dev/ttyACM1", None, 30, False) == {
        "port": "/dev/ttyACM1",
        "domain": 30,
        "stamped": False,
    }
    assert driver_options(None, "tb3_2", None, True) == {"namespace": "tb3_2", "stamped": True}


def test_format_telemetry() -> None:
    line = format_telemetry(
        1.5,
        (0.1, -0.5),
        Telemetry(
            connected=True,
            battery_v=12.1,
            wheel_velocity_mps=(0.14, 0.06),
            odometry=(0.1, 0.02, -0.3),
            extra={"retries": 2},
        ),
    )
    assert line.startswith("t=  1.50s cmd=(+0.100,-0.500) connected=yes battery=12.10V")
    assert "wheels=(+0.140,+0.060)m/s" in line and "odom=(+0.100,+0.020,-0.300)" in line
    assert line.endswith("retries=2")
    bare = format_telemetry(
        0.0, (0.0, 0.0), Telemetry(connected=False, extra={"error": "x", "torque": False})
    )
    assert "connected=no torque=off" in bare and bare.endswith("error=x")


def test_describe_start() -> None:
    t = Telemetry(extra={"port": "/dev/opencr", "model": "Burger", "firmware": 5, "x": 1})
    assert describe_start("serial", t) == (
        "drive: serial back end up (port=/dev/opencr, model=Burger, firmware=5)"
    )
    assert describe_start("sim", Telemetry()) == "drive: sim back end up"
