"""The Python API (rehearse/__init__.py and the subpackages' public layers): names, laziness, the README example."""

from __future__ import annotations

import ast
import importlib
import inspect
import os
import pkgutil
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from tests.conftest import REPO, missing

ENV = {**os.environ, "PYTHONPATH": str(REPO)}
# packages whose public names load on first use (rehearse/_lazy.py); motion and library import eagerly
LAZY = ["rehearse", "rehearse.music", "rehearse.show", "rehearse.stage", "rehearse.cues", "rehearse.record",
        "rehearse.track", "rehearse.render", "rehearse.synth"]
PUBLIC = [*LAZY, "rehearse.motion", "rehearse.library"]
HEAVY = ("numpy", "scipy", "cv2", "matplotlib", "PySide6", "mido", "librosa", "jsonschema", "sounddevice")


def _python(code: str, cwd: Path | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV, cwd=cwd,
                          timeout=timeout)


def test_importing_the_public_layers_loads_nothing_heavy():
    code = (f"import sys\nimport {', '.join(LAZY)}\n"
            f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))")
    p = _python(code)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[]"


def test_a_name_loads_on_first_use_and_is_then_a_plain_attribute():
    code = ("import sys\nimport rehearse\nassert 'numpy' not in sys.modules\n"
            "tm = rehearse.TempoMap\nfrom rehearse.music.timeline import TempoMap\n"
            "assert tm is TempoMap and 'numpy' in sys.modules\n"
            "assert vars(rehearse)['TempoMap'] is TempoMap\n"  # cached: no second trip through __getattr__
            "from rehearse.stage.plan import evaluate\nassert rehearse.plan is evaluate\nprint('ok')")
    p = _python(code)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "ok"


def test_the_main_names_of_issue_17_are_exported():
    import rehearse

    wanted = {"TempoMap", "read_bvh", "write_bvh", "Motion", "Skeleton", "StepLibrary", "Show", "load_show",
              "save_show", "plan", "synthesize", "CueList"}
    assert wanted <= set(rehearse.__all__)


@pytest.mark.parametrize("package", PUBLIC)
def test_every_public_name_resolves_and_says_what_it_is(package):
    mod = importlib.import_module(package)
    assert mod.__doc__ and mod.__doc__.strip(), package
    assert len(mod.__all__) == len(set(mod.__all__)), "a name listed twice"
    assert set(mod.__all__) <= set(dir(mod))
    for name in mod.__all__:
        value = getattr(mod, name)
        if not (inspect.isclass(value) or inspect.isroutine(value)):
            assert package != "rehearse", f"rehearse.{name}: the top level exports only types and functions"
            continue
        doc = inspect.getdoc(value) or ""
        # a dataclass without a docstring gets its signature as one: that says nothing about units
        assert doc.strip() and not doc.startswith(f"{value.__name__}("), f"{package}.{name} has no docstring"


@pytest.mark.parametrize("package", LAZY)
def test_static_imports_match_the_lazy_table(package):
    """Type checkers see the TYPE_CHECKING imports, the interpreter the lazy table: both must say the same."""
    mod = importlib.import_module(package)
    tree = ast.parse(Path(mod.__file__).read_text())
    block = next(n for n in tree.body if isinstance(n, ast.If) and getattr(n.test, "id", None) == "TYPE_CHECKING")
    static = {}
    for node in block.body:
        assert isinstance(node, ast.ImportFrom) and node.level == 1, ast.dump(node)
        for alias in node.names:
            target = "." + node.module + (f":{alias.name}" if alias.asname and alias.asname != alias.name else "")
            static[alias.asname or alias.name] = target
    assert static == mod._EXPORTS
    eager = set(mod.__all__) - set(mod._EXPORTS)
    assert all(name in vars(mod) for name in eager), eager  # what is not lazy is defined in the package itself


@pytest.mark.parametrize("package", PUBLIC)
def test_no_public_name_is_also_a_submodule(package):
    """``import rehearse.stage.plan`` rebinds ``rehearse.stage.plan`` to the module: a function of that name
    would change under its users' feet.  (motion's ``resample`` predates this rule and is the function.)"""
    mod = importlib.import_module(package)
    submodules = {m.name for m in pkgutil.iter_modules(mod.__path__)}
    assert set(mod.__all__) & submodules <= {"resample"}


def test_unknown_names_and_submodules_behave_as_without_lazy_loading():
    import rehearse
    import rehearse.stage

    with pytest.raises(AttributeError, match="module 'rehearse' has no attribute 'TempoMapp'"):
        rehearse.TempoMapp  # noqa: B018
    from rehearse.show import document
    from rehearse.stage import plan

    assert inspect.ismodule(plan) and plan.__name__ == "rehearse.stage.plan"
    assert document.Show is rehearse.Show


def test_the_package_is_typed():
    assert (REPO / "rehearse" / "py.typed").is_file()
    config = tomllib.loads((REPO / "pyproject.toml").read_text())
    assert "py.typed" in config["tool"]["setuptools"]["package-data"]["rehearse"]  # so the wheel ships it


def readme_example() -> str:
    """The first Python block of the README's "Use from Python" section."""
    text = (REPO / "README.md").read_text()
    section = text.split("\n## Use from Python\n", 1)[1].split("\n## ", 1)[0]
    match = re.search(r"^```python\n(.*?)^```$", section, re.S | re.M)
    assert match, "no ```python block in the README's Use from Python section"
    return match.group(1)


def test_the_readme_example_runs_and_does_what_it_says(tmp_path):
    p = _python(readme_example(), cwd=tmp_path, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "cue 2 'Marks for the diagonal': at 5.1" in p.stdout

    import rehearse
    from rehearse.synth import stage_track

    show = rehearse.load_show(tmp_path / "show.json")
    assert [c.number for c in show.cue_list] == ["1", "2", "3"]
    tm = show.music.tempo_map
    assert tm.measure_count == 8
    motion = rehearse.read_bvh(tmp_path / "d1.bvh")
    with rehearse.StepLibrary.open(tmp_path / "steps") as lib:
        assert {c.step for c in lib.clips()} == {"salsa basic"}
        up, mpu = lib.up, lib.metres_per_unit
    # one frame per library frame from the first downbeat to the end of measure 8
    assert abs(motion.frame_count - 1 - tm.measure_start_s(9) * motion.fps) <= 1.0
    # the dancer ends on the plan's last mark (the stored plan: [x m, y m, facing deg] per measure end)
    x, y, _ = show.plan.rows()[8].positions["d1"]
    xy, _ = stage_track(motion, up, mpu)
    assert abs(xy[-1, 0] - x) < 0.05 and abs(xy[-1, 1] - y) < 0.05, (xy[-1], (x, y))


def test_the_api_reference_has_a_page_for_every_exported_name(tmp_path):
    """``make docs`` in small: pdoc renders the top-level layer with a section per exported name."""
    try:  # in the test extra, so `make test` has it: skips outside CI only, fails in CI
        import pdoc  # noqa: F401
    except ImportError:
        missing("pdoc is not installed (pip install -e '.[test]')")
    p = subprocess.run([sys.executable, "-W", "error::UserWarning", "-m", "pdoc", "--docformat", "restructuredtext",
                        "-o", str(tmp_path), "rehearse"], capture_output=True, text=True, env=ENV, timeout=300)
    assert p.returncode == 0, p.stderr
    import rehearse

    page = (tmp_path / "rehearse.html").read_text()
    absent = [n for n in rehearse.__all__ if f'<section id="{n}">' not in page]
    assert not absent
