"""PX4 custom-mode numbers: encode/decode round trips and the values MAVSDK uses."""

from __future__ import annotations

import pytest

from sitl_bridge.px4 import (
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    AutoSubMode,
    FlightMode,
    MainMode,
    base_mode_for,
    decode_custom_mode,
    encode_custom_mode,
)


@pytest.mark.parametrize("mode", list(FlightMode))
def test_every_flight_mode_round_trips_through_custom_mode(mode: FlightMode) -> None:
    assert FlightMode.from_custom_mode(mode.custom_mode) is mode
    assert decode_custom_mode(mode.custom_mode) == (mode.main, mode.sub)


@pytest.mark.parametrize("main", list(MainMode))
@pytest.mark.parametrize("sub", list(AutoSubMode))
def test_encode_decode_round_trip(main: MainMode, sub: AutoSubMode) -> None:
    assert decode_custom_mode(encode_custom_mode(main, sub)) == (main, sub)


def test_known_values() -> None:
    assert FlightMode.OFFBOARD.custom_mode == 6 << 16 == 393216
    assert FlightMode.HOLD.custom_mode == (4 << 16) | (3 << 24)
    assert FlightMode.LAND.custom_mode == (4 << 16) | (6 << 24)
    assert FlightMode.TAKEOFF.custom_mode == (4 << 16) | (2 << 24)


def test_sub_mode_is_ignored_outside_auto() -> None:
    assert FlightMode.from_main_sub(MainMode.POSCTL, 5) is FlightMode.POSCTL
    assert FlightMode.from_main_sub(MainMode.AUTO, 0) is None
    assert FlightMode.from_custom_mode(encode_custom_mode(99)) is None


def test_encode_rejects_out_of_range() -> None:
    with pytest.raises(ValueError):
        encode_custom_mode(256)


def test_base_mode_bits() -> None:
    disarmed = base_mode_for(FlightMode.HOLD, armed=False)
    armed = base_mode_for(FlightMode.OFFBOARD, armed=True)
    assert disarmed & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not disarmed & MAV_MODE_FLAG_SAFETY_ARMED
    assert armed & MAV_MODE_FLAG_SAFETY_ARMED and armed & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
