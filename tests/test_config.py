"""Configuration files (rehearse/config.py)."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.config import (
    BUNDLED_DATA,
    CONFIG_FILES,
    DEFAULT_PATH,
    DEVICE_RIGS,
    MOCAP_PRESETS,
    ConfigError,
    bundled_path,
    config_from_text,
    load_config,
)
from rehearse.cues.looks import load_rig
from rehearse.drivers.osc_mocap import load_preset
from rehearse.errors import RehearseError
from rehearse.show.document import Stage


def test_defaults_describe_the_stage_convention_and_simulated_devices():
    cfg = load_config()
    assert cfg.get("stage.width") == 12.0 and cfg.get("stage.depth") == 8.0
    assert all(v == "sim" for v in cfg.get("devices").values())
    text = DEFAULT_PATH.read_text()
    assert "centre stage on the front edge" in text and "UPSTAGE" in text
    stage = Stage.default(*cfg.stage())
    assert stage.contains(0, 0) and stage.contains(-6, 8) and not stage.contains(6.1, 1)


def test_a_user_file_overrides_and_typos_are_errors_with_the_line():
    cfg = config_from_text("[stage]\nwidth = 10.0\n", "my.toml")
    assert cfg.get("stage.width") == 10.0 and cfg.get("stage.depth") == 8.0
    with pytest.raises(ConfigError, match=r"^my.toml:3: unknown key 'stage.widht'"):
        config_from_text("# mine\n[stage]\nwidht = 10\n", "my.toml")
    with pytest.raises(ConfigError, match=r"my.toml:2: stage.depth: expected a number, got text"):
        config_from_text("[stage]\ndepth = 'deep'\n", "my.toml")
    with pytest.raises(ConfigError, match=r"^my.toml:1:7: .*\(not valid TOML\)$"):
        config_from_text("[stage\n", "my.toml")


@settings(max_examples=200, deadline=1000)
@given(st.text(max_size=200))
def test_fuzz_config_text(text):
    try:
        config_from_text(text, "fuzz.toml")
    except ConfigError as exc:
        assert str(exc).startswith("fuzz.toml") and "\n" not in str(exc)


def test_shipped_files_are_found_through_the_installed_packages():
    """config/ and rehearse/data are found as package resources, so an installed wheel has them too."""
    assert CONFIG_FILES == bundled_path("rehearse.config_files") and DEFAULT_PATH.is_file()
    names = sorted(p.stem for p in MOCAP_PRESETS.glob("*.toml"))
    assert {"kinectv2", "natnet", "osceleton", "rehearse"} <= set(names)
    assert load_preset("kinectv2", MOCAP_PRESETS).name == "kinectv2"
    patch, heads = load_rig(DEVICE_RIGS / "demo-rig.toml")
    assert patch and heads
    assert any((BUNDLED_DATA / "midi").glob("*.mid")) and any((BUNDLED_DATA / "bvh").glob("*.bvh"))


def test_a_resource_not_on_disk_is_refused_by_name(monkeypatch):
    """A zipped install cannot hand real paths to the readers and players; it is an error, not a crash later."""
    import io
    import zipfile
    from importlib import resources

    zipped = zipfile.Path(zipfile.ZipFile(io.BytesIO(), "w"))  # what files() returns for a zipimported package
    monkeypatch.setattr(resources, "files", lambda package: zipped)
    with pytest.raises(RehearseError, match="rehearse.config_files is not installed as files on disk"):
        bundled_path("rehearse.config_files", "default.toml")
