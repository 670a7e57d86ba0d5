"""Config schema: defaults, overrides, round trip, and bad input (exit code 2, key named)."""
import subprocess
import sys

import pytest

from mpsjax import cli, config

GOOD = """
dim = 2
l0 = 0.02
[tank]
length = 0.92
height = 0.62
fill_depth = 0.31
[[probes]]
name = "P1"
position = [0.0, 0.06]
"""

# (description, extra TOML or overrides, key expected in the message)
BAD = [
    ("unknown top-level key", "resolution = 3\n", "resolution"),
    ("unknown solver key (typo)", "[solver]\ncg_tol_ = 1e-8\n", "solver.cg_tol_"),
    ("dim not 2 or 3", {"dim": 4}, "dim"),
    ("negative l0", {"l0": -0.01}, "l0"),
    ("l0 as string", {"l0": "fine"}, "l0"),
    ("tank length zero", {"tank.length": 0.0}, "tank.length"),
    ("fill deeper than tank", {"tank.fill_depth": 0.7}, "tank.fill_depth"),
    ("dt above CFL bound", {"solver.dt": 0.05}, "solver.dt"),
    ("smallest substep above CFL bound", {"solver.dt": 0.05, "solver.dt_control": "cfl", "solver.max_substeps": 2}, "solver.dt"),
    ("cfl_target at cfl_max", {"solver.dt_control": "cfl", "solver.cfl_target": 0.5}, "solver.cfl_target"),
    ("unknown dt_control", {"solver.dt_control": "auto"}, "solver.dt_control"),
    ("max_substeps zero", {"solver.max_substeps": 0}, "solver.max_substeps"),
    ("gamma above 1", {"solver.gamma": 1.5}, "solver.gamma"),
    ("bad precision", {"solver.precision": "float16"}, "solver.precision"),
    ("bad gradient form", {"solver.gradient": "upwind"}, "solver.gradient"),
    ("probe not on a wall", {"probes.0.position": [0.3, 0.06]}, "probes.0.position"),
    ("probe outside tank", {"probes.0.position": [0.0, 0.9]}, "probes.0.position"),
    ("probe wrong dimension", {"probes.0.position": [0.0, 0.1, 0.06]}, "probes.0.position"),
    ("baffle outside tank", {"baffles.0.height": 0.1, "baffles.0.length": 1.5}, "baffles.0.length"),
    ("baffle thicker than long", {"baffles.0.height": 0.1, "baffles.0.length": 0.01, "baffles.0.thickness": 0.05}, "baffles.0.thickness"),
    ("baffle without height", {"baffles.0.length": 0.3}, "baffles.0.height"),
    ("l0 too coarse for tank", {"l0": 0.5}, "tank."),
    ("end_time negative", {"run.end_time": -1.0}, "run.end_time"),
    ("bool given as number", {"solver.collision": 1}, "solver.collision"),
    ("cg_max_iter fractional", {"solver.cg_max_iter": 10.5}, "solver.cg_max_iter"),
    ("duplicate probe name", {"probes.1.name": "P1", "probes.1.position": [0.0, 0.2]}, "probes.1.name"),
    ("list index out of range", {"probes.5.name": "X"}, "probes.5"),
    ("motion kind unknown", {"motion.kind": "wobble"}, "motion.kind"),
    ("unknown key, closest suggested", "[run]\ncheckpoint_evry = 0.1\n", "did you mean 'checkpoint_every'"),
    ("dt infinite", "[solver]\ndt = inf\n", "solver.dt"),
    ("integer beyond float range", "[solver]\ncg_max_iter = 1" + "0" * 400 + "\n", "solver.cg_max_iter"),
    ("checkpoint_every nan", "[run]\ncheckpoint_every = nan\n", "run.checkpoint_every"),
    ("checkpoint_keep negative", {"run.checkpoint_keep": -1}, "run.checkpoint_keep"),
    ("checkpoint_keep fractional", {"run.checkpoint_keep": 2.5}, "run.checkpoint_keep"),
    ("checkpoint_wall as string", {"run.checkpoint_wall": "hourly"}, "run.checkpoint_wall"),
    ("memory_limit negative", {"run.memory_limit": -1.0}, "run.memory_limit"),
    ("DS at the explicit stage", {"solver.collision_model": "ds", "solver.collision_stage": "explicit"},
     "solver.collision_stage"),
    ("source unknown", {"solver.source": "ecs"}, "solver.source"),
    ("ds_distance above l0", {"solver.ds_distance": 1.2}, "solver.ds_distance"),
]


def test_defaults_and_round_trip():
    """A minimal file gets every default, and to_toml -> loads reproduces the same Config."""
    c = config.loads(GOOD)
    assert c.solver.gamma == 0.01 and c.solver.dt == 5e-4 and c.fluid.density == 1000.0
    assert config.loads(config.to_toml(c)) == c


def test_overrides_dotted_paths():
    """--set KEY=VALUE parses TOML values, reaches nested and list entries, and appends at len(list)."""
    c = config.loads(GOOD)
    ov = dict(config.parse_override(s) for s in
              ["solver.dt=2.5e-4", "solver.precision=float32", "probes.0.position=[0.92, 0.1]",
               "baffles.0.height=0.1", "run.progress=false"])
    c2 = c.with_overrides(ov)
    assert c2.solver.dt == 2.5e-4 and c2.solver.precision == "float32"
    assert c2.probes[0].position == (0.92, 0.1)
    assert len(c2.baffles) == 1 and c2.baffles[0].height == 0.1 and c2.baffles[0].length == 0.3
    assert c2.run.progress is False


@pytest.mark.parametrize("desc,bad,key", BAD, ids=[b[0] for b in BAD])
def test_bad_config_names_key(tmp_path, capsys, desc, bad, key):
    """Each malformed config exits with code 2 and a one-line message naming the key."""
    text = GOOD + (bad if isinstance(bad, str) else "")
    f = tmp_path / "c.toml"
    f.write_text(text)
    args = ["run", str(f), "--out", str(tmp_path / "out"), "--no-progress"]
    if isinstance(bad, dict):
        for k, v in bad.items():
            args += ["--set", f"{k}={_toml(v)}"]
    code = cli.main(args)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1, err
    assert key in err, err
    assert not (tmp_path / "out").exists()


def _toml(v):
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v)


def test_unknown_key_suggests_closest(tmp_path):
    """An unknown key's message names the closest valid key."""
    with pytest.raises(config.ConfigError) as e:
        config.loads(GOOD + "[solver]\ngama = 0.01\n")
    assert "gamma" in str(e.value) and e.value.key == "solver.gama"


def test_invalid_toml_and_missing_file(tmp_path, capsys):
    """A file that is not TOML, or is missing, is exit code 2 with one line."""
    f = tmp_path / "broken.toml"
    f.write_text("dim = = 2")
    assert cli.main(["run", str(f), "--out", str(tmp_path / "o")]) == 2
    assert cli.main(["run", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "not valid TOML" in err[0] and "cannot be read" in err[1]


def test_exit_code_in_subprocess(tmp_path):
    """The console entry point really exits with 2 (no traceback) for a bad value."""
    f = tmp_path / "c.toml"
    f.write_text(GOOD)
    r = subprocess.run([sys.executable, "-m", "mpsjax.cli", "run", str(f), "--out", str(tmp_path / "o"),
                        "--set", "solver.gamma=2"], capture_output=True, text=True)
    assert r.returncode == 2
    assert "solver.gamma" in r.stderr and "Traceback" not in r.stderr


def test_bundled_configs_are_valid():
    """Every config in configs/ loads and validates."""
    import pathlib

    for p in sorted((pathlib.Path(__file__).parents[1] / "configs").glob("*.toml")):
        config.load(str(p))


def test_readme_links_the_schema_and_points_inside_the_repository():
    """README.md links docs/config.md (the generated schema, tested above) and points at no file
    outside the repository: a clone has no ../shared."""
    import pathlib

    root = pathlib.Path(__file__).parents[1]
    readme = (root / "README.md").read_text()
    assert "docs/config.md" in readme and "../shared" not in readme
    for cfg in (root / "configs").glob("*.toml"):
        assert "../shared" not in cfg.read_text(), cfg


# ---------------------------------------------------------------------------- property test
from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402

NUMERIC_KEYS = sorted((f"{sec}.{k}" if sec else k) for sec, spec in config.SECTIONS.items()
                      for k, f in spec.items() if f.kind in ("int", "float"))
ANY_VALUE = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.floats(min_value=0.0, max_value=2.0),
    st.sampled_from([float("nan"), float("inf"), -float("inf"), 1e308, -1e308, 5e-324, -0.0, 0.0, 1e-12]),
    st.integers(), st.integers(min_value=-10, max_value=10),
    st.sampled_from([10 ** 400, -(10 ** 400), 2 ** 63, 2 ** 1000]),
    st.text(max_size=5), st.booleans(), st.none(),
    st.lists(st.one_of(st.floats(), st.integers(), st.text(max_size=2)), max_size=3),
    st.dictionaries(st.text(max_size=2), st.integers(), max_size=2),
)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(values=st.dictionaries(st.sampled_from(NUMERIC_KEYS), ANY_VALUE, min_size=1, max_size=3),
       kind=st.sampled_from([None, "roll", "sway", "roll_sway"]))
def test_any_value_of_a_numeric_field_is_a_config_error_or_valid(values, kind):
    """Whatever values one to three numeric fields get (nan, inf, huge, negative, ints, strings,
    lists, bools, tables; with or without a moving tank), config.loads either returns a valid
    Config holding them or raises ConfigError; nothing else escapes (no TypeError, OverflowError,
    ZeroDivisionError, ...)."""
    overrides = dict(values, **({"motion.kind": kind} if kind else {}))
    try:
        c = config.loads(GOOD, overrides)
    except config.ConfigError as e:
        assert e.key and str(e)
        return
    assert isinstance(c, config.Config)
    for key, value in values.items():
        sec, _, name = key.rpartition(".")
        got = getattr(getattr(c, sec) if sec else c, name)
        spec = config.SECTIONS.get(sec, {}).get(name)
        if value is None and spec is not None and spec.optional:  # an optional field's None is "unset"
            assert got is None, key
            continue
        assert isinstance(got, (int, float)) and not isinstance(got, bool) and got == value, key
    assert config.loads(config.to_toml(c)) == c


def test_docs_config_page_is_the_generated_schema_page():
    """docs/config.md is exactly what ``python -m mpsjax.config`` prints (config.schema_page()), so
    the documented keys, defaults, bounds and meanings stay those of the code. Regenerate it with
    ``python -m mpsjax.config > docs/config.md``."""
    import pathlib

    page = (pathlib.Path(__file__).parents[1] / "docs" / "config.md").read_text()
    assert page == config.schema_page(), "docs/config.md is stale: run python -m mpsjax.config > docs/config.md"
    for line in config.schema_markdown().splitlines()[2:]:
        assert line.split(" | ")[0] + " |" in page, line  # every key has its row
    out = subprocess.run([sys.executable, "-m", "mpsjax.config"], capture_output=True, text=True, check=True).stdout
    assert out == page


@pytest.mark.parametrize("sets,key,words", [
    ({"solver.laplacian": "projection", "solver.cg_preconditioner": "multigrid"}, "solver.cg_preconditioner", "projection"),
    ({"solver.density_correction": "position", "solver.source": "hs"}, "solver.density_correction", "mixed"),
    ({"solver.density_correction": "position", "solver.laplacian": "projection"}, "solver.density_correction", "standard"),
    ({"solver.density_correction": "position", "solver.pressure_split": "hydrostatic"}, "solver.density_correction", "pressure_split"),
])
def test_step_forms_that_do_not_combine_are_config_errors(sets, key, words):
    """The step's forms of issue 24 that are not built together (the projection has no assembled
    matrix for multigrid; the position-only density correction splits the mixed source and is
    built on the standard and 'hl' Laplacians without the split) are refused, naming the field."""
    with pytest.raises(config.ConfigError) as e:
        config.loads(GOOD, sets)
    assert e.value.key == key and words in str(e.value)
