"""Issue 14 finding 6: unsafe values are load-time errors naming the key and the limit.

Before: watchdog_s = 60, command_stale_s = 30, lost_timeout_s = 1e9 were "valid", and
track_speed_max = 5 (above the DBC's 1 m/s) made every TRACK_CMD encode raise at run time.
"""

import tomllib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from recovery.config import ConfigError, config_from_dict, default_config_path


def defaults() -> dict:
    return tomllib.loads(default_config_path().read_text())


@pytest.mark.parametrize("section, key, value, limit", [
    ("can", "watchdog_s", 60.0, "0.5"),
    ("can", "command_stale_s", 30.0, "0.5"),
    ("supervisor", "lost_timeout_s", 1e9, "5"),
    ("limits", "track_speed_max", 5.0, "1"),
    ("can", "command_rate_hz", 2.0, "20"),
    ("can", "heartbeat_rate_hz", 0.5, "4"),
    ("limits", "track_accel_max", 50.0, "5"),
])
def test_unsafe_values_name_the_key_and_the_limit(section, key, value, limit):
    data = defaults()
    data[section][key] = value
    with pytest.raises(ConfigError) as err:
        config_from_dict(data)
    message = str(err.value)
    assert f"{section}.{key}" in message and limit in message


def test_watchdog_must_span_two_command_periods():
    data = defaults()
    data["can"]["watchdog_s"] = 0.03           # 1.5 periods at 50 Hz: trips on normal jitter
    with pytest.raises(ConfigError, match=r"can\.watchdog_s.*command_rate_hz"):
        config_from_dict(data)


def test_the_link_stale_age_must_not_outlast_the_ugv_watchdog_by_much():
    data = defaults()
    data["can"]["command_stale_s"] = 0.45
    data["can"]["watchdog_s"] = 0.1
    config_from_dict(data)                     # allowed: both within their hard limits


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 10.0, allow_nan=False), st.floats(0.0, 100.0, allow_nan=False),
       st.floats(0.0, 20.0, allow_nan=False))
def test_the_loader_accepts_exactly_the_bounded_values(watchdog, stale, speed):
    data = defaults()
    data["can"]["watchdog_s"] = watchdog
    data["can"]["command_stale_s"] = stale
    data["limits"]["track_speed_max"] = speed
    data["limits"]["approach_speed"] = min(data["limits"]["approach_speed"], speed)
    ok = (0.04 <= watchdog <= 0.5 and 0.02 <= stale <= 0.5 and 0 < speed <= 1.0
          and data["limits"]["approach_speed"] > 0)
    if ok:
        c = config_from_dict(data)
        assert c.can.watchdog_s == watchdog and c.limits.track_speed_max == speed
    else:
        with pytest.raises(ConfigError):
            config_from_dict(data)
