"""experiments/bitwise_check.py's comparison functions on tiny inputs (no simulation is run)."""
import importlib.util
import math
import pathlib

_PATH = pathlib.Path(__file__).resolve().parents[1] / "experiments" / "bitwise_check.py"
_spec = importlib.util.spec_from_file_location("bitwise_check", _PATH)
bc = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bc)

P1 = 494.65411475128315
CSV = f"time,P1,P2\n0.0025,{P1!r},78.5\n0.0075,211.7,0.0\n"


def test_identical_series():
    r = bc.compare_series(CSV, CSV.encode())
    assert r["identical"] and r["rows_a"] == r["rows_b"] == 2 and r["first_diff"] is None


def test_one_ulp_is_reported():
    b = CSV.replace(repr(P1), repr(math.nextafter(P1, math.inf)))
    r = bc.compare_series(CSV, b)
    assert not r["identical"]
    assert r["first_diff"]["row"] == 0 and r["first_diff"]["column"] == "P1" and r["first_diff"]["time"] == 0.0025
    assert r["max_abs"] == math.ulp(P1) and r["columns"]["P2"]["max_abs"] == 0.0


def test_row_count_and_summary_fields():
    r = bc.compare_series(CSV, CSV + "0.0125,1.0,2.0\n")
    assert not r["identical"] and "rows 2 vs 3" in r["note"]
    nan = {"status": "ok", "steps": 10, "peaks": {"P1": float("nan")}}
    assert bc.compare_summary(nan, dict(nan)) == []
    assert bc.compare_summary(nan, {**nan, "steps": 11}) == ["steps: 10 != 11"]


def test_drop_columns_keeps_the_other_fields_bytes():
    """--new-columns: a column the new side adds is left out before the byte comparison, and the
    rest of the file compares identical (text or bytes)."""
    new = "time,P1,dt,P2\n0.005,1.25,0.0005,2.5\n0.015,1.5,0.0005,3.0\n"
    old = "time,P1,P2\n0.005,1.25,2.5\n0.015,1.5,3.0\n"
    assert bc.drop_columns(new, ["dt"]) == old and bc.drop_columns(new.encode(), ["dt"]) == old.encode()
    assert bc.compare_series(old, bc.drop_columns(new, ["dt"]))["identical"]
    assert bc.drop_columns(new, []) == new
