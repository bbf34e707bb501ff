"""Configuration files (rehearse/config.py)."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.config import DEFAULT_PATH, ConfigError, config_from_text, load_config


def test_defaults_describe_the_stage_convention_and_simulated_devices():
    cfg = load_config()
    assert cfg.get("stage.width") == 12.0 and cfg.get("stage.depth") == 8.0
    assert all(v == "sim" for v in cfg.get("devices").values())
    text = DEFAULT_PATH.read_text()
    assert "centre stage on the front edge" in text and "UPSTAGE" in text
    stage = cfg.stage()
    assert stage.contains(0, 0) and stage.contains(-6, 8) and not stage.contains(6.1, 1)


def test_a_user_file_overrides_and_typos_are_errors_with_the_line():
    cfg = config_from_text("[stage]\nwidth = 10.0\n", "my.toml")
    assert cfg.get("stage.width") == 10.0 and cfg.get("stage.depth") == 8.0
    with pytest.raises(ConfigError, match=r"^my.toml:3: unknown key 'stage.widht'"):
        config_from_text("# mine\n[stage]\nwidht = 10\n", "my.toml")
    with pytest.raises(ConfigError, match=r"my.toml:2: stage.depth: expected a number, got text"):
        config_from_text("[stage]\ndepth = 'deep'\n", "my.toml")
    with pytest.raises(ConfigError, match=r"my.toml: .*line 1"):
        config_from_text("[stage\n", "my.toml")


@settings(max_examples=200, deadline=1000)
@given(st.text(max_size=200))
def test_fuzz_config_text(text):
    try:
        config_from_text(text, "fuzz.toml")
    except ConfigError as exc:
        assert str(exc).startswith("fuzz.toml") and "\n" not in str(exc)
