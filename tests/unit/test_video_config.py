"""Video settings are validated like the rest of the config: a bad value names its field."""

from __future__ import annotations

from pathlib import Path

import pytest

from rigconsole.config import ConfigError, load_config


def test_video_defaults_are_the_old_systems_recommended_size_with_tuned_h264() -> None:
    video = load_config().video
    assert video.default_preset == "800x600" and video.codec == "h264"
    assert video.h264_preset == "ultrafast" and video.fanout
    assert video.bitrate_bps["800x600"] <= 2_500_000  # the budget per eye
    assert video.ice_servers == []  # host candidates only unless configured


@pytest.mark.parametrize(
    ("toml", "field"),
    [
        ('[video]\ndefault_preset = "1920x1080"\n', "video.default_preset"),
        ("[video]\nrate_hz = 0\n", "video.rate_hz"),
        ('[video]\ncodec = "av1"\n', "video.codec"),
        ('[video.bitrate_bps]\n"800x600" = 10\n', "video.bitrate_bps"),
    ],
)
def test_bad_video_values_are_refused_with_file_and_field(
    tmp_path: Path, toml: str, field: str
) -> None:
    extra = tmp_path / "bad.toml"
    extra.write_text(toml)
    with pytest.raises(ConfigError) as err:
        load_config(extra)
    assert field in str(err.value) and "bad.toml" in str(err.value)


def test_stun_and_turn_servers_are_configurable(tmp_path: Path) -> None:
    extra = tmp_path / "ice.toml"
    extra.write_text(
        '[[video.ice_servers]]\nurls = ["turn:turn.example.org:3478"]\n'
        'username = "rig"\ncredential = "secret"\n'
    )
    servers = load_config(extra).video.ice_servers
    assert servers[0].urls == ["turn:turn.example.org:3478"] and servers[0].username == "rig"
