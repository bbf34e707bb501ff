"""The configuration files shipped with rehearse, installed as ``rehearse.config_files``.

Defaults (``default.toml``), device rigs (``devices/``) and mocap presets (``mocap/``). This file
makes the folder a package so that :func:`importlib.resources.files` finds them from a wheel and
from an editable install alike; code never reaches them through ``__file__``.
"""
