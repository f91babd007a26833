"""The one unit grammar (granxr.units.parse_units), shared by unit-system conversion and
the exporters' unit factors."""

import math

import pytest

import granxr.units as units
from granxr.io.export import _common as ex
from granxr.units import SYSTEMS, conversion, parse_units

SPELLINGS = [
    ("m^2", "m2"),
    ("m/s", "m s-1"),
    ("m/s/s", "m s-2"),
    ("angstrom/picosecond", "angstrom picosecond-1"),
    ("kg m^2 s^-1", "kg m2 s-1"),
    ("1/s", "s-1"),
    ("µm", "um"),
    ("m s+1", "m s"),
]


@pytest.mark.parametrize(("a", "b"), SPELLINGS)
def test_spellings_of_the_same_unit_parse_the_same(a, b):
    assert parse_units(a) == parse_units(b)
    for system in SYSTEMS:
        fa, ua = conversion(a, system)
        fb, ub = conversion(b, system)
        assert math.isclose(fa, fb, rel_tol=1e-14)
        assert ua == ub or system == "si"  # si keeps the author's spelling when factor is 1


@pytest.mark.parametrize("bad", ["", "   ", "m/", "/s", "2m", "m s--1", "m*s", "m-"])
def test_malformed_strings(bad):
    with pytest.raises(ValueError):
        parse_units(bad)
    assert conversion(bad, "micro") == (1.0, bad)  # conversion leaves what it cannot read
    with pytest.raises(ValueError):
        ex.unit_factor(bad, "m")


def test_unknown_symbols_are_carried_by_conversion_and_refused_by_export():
    factor, dims, other = parse_units("um K-1")
    assert other == ["K-1"] and dims["L"] == 1 and factor == 1e-6
    assert conversion("W m-1 K-1", "cgs") == (1e5, "g cm s-3 K-1")
    with pytest.raises(ValueError, match="unknown unit 'K-1'"):
        ex.unit_factor("m K-1", "m")


def test_angles_and_amounts():
    # degree and mol are known (the exporters convert them) but the four unit systems
    # have no angle or amount of their own: conversion keeps them as written
    assert conversion("degree s-1", "micro") == (1e-6, "us-1 degree")  # carried at the end
    assert conversion("rad s-1", "nano") == (1e-9, "rad ns-1")
    assert math.isclose(ex.unit_factor("degree", "rad"), math.pi / 180, rel_tol=1e-14)
    per_particle = 4184.0 / 6.02214076e23 / 1e-10
    assert math.isclose(1 / ex.unit_factor("N", "kcal mol-1 angstrom-1"), per_particle)


@pytest.mark.parametrize("system", sorted(SYSTEMS))
@pytest.mark.parametrize(
    "unit", ["m", "m s-1", "kg m-3", "N", "Pa", "J", "W", "kg m2", "rad s-1", "m2 s-2", "ps-1"]
)
def test_conversion_and_export_factors_agree(unit, system):
    factor, target = conversion(unit, system)
    assert math.isclose(ex.unit_factor(unit, target), factor, rel_tol=1e-14)


def test_one_symbol_table_for_both(monkeypatch):
    # a symbol added to granxr.units is known to conversion and to the exporters alike
    monkeypatch.setitem(units._SYMBOLS, "furlong", (201.168, {"L": 1}))
    assert conversion("furlong", "si") == (201.168, "m")
    assert ex.unit_factor("furlong", "m") == 201.168
    assert ex.length_time_units("furlong s-1", "angstrom", "ps") == "angstrom ps-1"
    assert not hasattr(ex, "parse_units")
