"""The CLI's shared pieces (vprtool.commands.common): flags over --set over the config file."""

from __future__ import annotations

from vprtool.commands.common import fmt_time, load_cfg, role_flags


def test_flags_win_over_set_and_none_means_not_given() -> None:
    cfg = load_cfg(
        None,
        ["filter.particles=500", "topics.scan=/from_set"],
        7,
        **role_flags("/from_flag", None, None, "base_footprint"),
    )
    assert cfg.filter.particles == 500 and cfg.seed == 7
    assert cfg.topics.scan == "/from_flag" and cfg.frames.base == "base_footprint"
    default = load_cfg(None, None)
    assert cfg.topics.odom == default.topics.odom  # an odometry flag not given keeps the config's


def test_fmt_time_is_utc_with_milliseconds() -> None:
    assert fmt_time(1_700_000_000_123_456_789) == "2023-11-14T22:13:20.123+00:00"
