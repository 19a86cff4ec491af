"""The demo's report text."""

import re

import pytest

from faceskin.errors import InputError
from faceskin.experiments.demo import timing_summary
from faceskin.experiments.demo_population import PopulationDemo


def test_timing_summary_nests_the_basis_refit():
    """The stage list shows the nested "NMF basis: ..." times inside the stage that holds them (no double count)."""
    timings = {"lumitexels": 24.0, "NMF basis: data gather": 5.0, "NMF basis: data refit (k=4)": 3.0,
               "NMF (k=4) + refit": 106.0, "bake": 6.0}
    text = timing_summary(timings)
    assert text == "lumitexels 24 s, NMF (k=4) + refit 106 s (of which data gather 5 s, data refit (k=4) 3 s), bake 6 s"
    outside = re.sub(r" \(of which .*? s\)", "", text)  # the top-level list adds up to the stages' total
    top = [float(t) for t in re.findall(r"(\d+) s", outside)]
    assert sum(top) == sum(v for k, v in timings.items() if not k.startswith("NMF basis:"))


def test_timing_summary_keeps_trailing_nested_entries():
    assert timing_summary({"bake": 6.0, "NMF basis: data gather": 5.0}) == "bake 6 s, data gather 5 s"
    assert timing_summary({}) == ""


def test_population_demo_samples_enough_for_the_analysis():
    """Each fit's NMF sample holds at least the points a face the analysis draws from it."""
    for cfg in (PopulationDemo(), PopulationDemo.quick()):
        assert cfg.nmf_points >= cfg.points_per_face
    with pytest.raises(InputError, match="nmf_points"):
        PopulationDemo(nmf_points=500, points_per_face=1000)
