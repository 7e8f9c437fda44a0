"""The thesis-reproduction studies run headless in their quick mode, write their files, and every
"ours" of their comparison.json is a finite number; the report collects them."""

import json
import math

import pytest

from studies import appendix_a, report, thesis_ch3, thesis_ch4, thesis_prelim

STUDIES = {"thesis_ch3": thesis_ch3, "thesis_ch4": thesis_ch4, "thesis_prelim": thesis_prelim,
           "appendix_a": appendix_a}
FILES = {
    "thesis_ch3": ["convergence.csv", "fig3-3_convergence.png", "fig3-4_sf2b.png", "fig3-5_sf2a.png",
                   "sf2a/trajectory.csv", "sf2b/summary.json"],
    "thesis_ch4": ["sizes.csv", "fig4-18_trajectory.png", "fig4-19_velocity.png", "fig4-20_shackle_force.png",
                   "fig4-5b_body_contact.png", "medium/trajectory.csv", "large/summary.json"],
    "thesis_prelim": ["walls_sweep.csv", "fig4-22_head_angles.png", "fig4-23_neck_motion.png",
                      "fig4-24_neck_path.png", "fig_head_step.png", "fig4-25_walls_snapshots.png",
                      "fig4-26_walls_trajectory.png", "fig4-27_walls_3d.png", "fig_walls_sweep.png",
                      "walls/trajectory.csv"],
    "appendix_a": ["readings.csv", "fig_a2_decay.png"],
}


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    root = tmp_path_factory.mktemp("results")
    for name, mod in STUDIES.items():
        mod.main(root / name, quick=True)
    return root


@pytest.mark.parametrize("name", list(STUDIES))
def test_study_writes_files_and_finite_ours(results, name):
    out = results / name
    for f in FILES[name]:
        assert (out / f).is_file() and (out / f).stat().st_size > 0, f
    doc = json.loads((out / "comparison.json").read_text())
    assert doc["study"] == name and doc["rows"]
    for r in doc["rows"]:
        assert {"quantity", "thesis", "ours", "unit", "difference", "reason"} <= set(r), r
        assert isinstance(r["ours"], float) and math.isfinite(r["ours"]), r
        assert r["reason"], r
        if isinstance(r["thesis"], (int, float)):
            assert r["difference"] == pytest.approx(r["ours"] - r["thesis"])
    for fig in doc["figures"]:
        assert (out / fig).is_file(), fig


def test_prepare_returns_scenarios():
    assert set(thesis_ch3.prepare(0.01)) == {"sf2a", "sf2a_rest", "sf2b", "sf2b_rest", "sf2b_32deg", "sf2b_printed",
                                              "sf2b_consistent_old"}
    sizes = thesis_ch4.prepare(0.01)
    assert set(sizes) == {"small", "medium", "large"}
    # the size rules keep the medium bird's chain as the file gives it
    assert sizes["medium"].phases[2].initial.phi == thesis_ch4.load_scenario(thesis_ch4.FILE).phases[2].initial.phi
    assert set(thesis_prelim.prepare(0.01)) == {"chain", "walls", "nowalls", "nowalls_nogravity"}


def test_report_collects_every_study(results):
    p = report.main(results)
    text = p.read_text()
    for name in STUDIES:
        assert f"## {name}" in text
        doc = json.loads((results / name / "comparison.json").read_text())
        for fig in doc["figures"]:
            assert f"]({name}/{fig})" in text
    table = text.split("## Numbers the thesis quotes")[1].split("\n## ")[0]
    assert table.count("\n| ") >= 1 + len(report.QUOTES)


def test_old_reading_beside_the_new_default(results):
    """Where a default changed (issue 12) the row carries the old reading's value, and the
    report shows it: under the printed 30 deg finger the F-1 body lands farther from the
    pivot than under the default push toward it."""
    rows = {r["id"]: r for r in json.loads((results / "thesis_ch4" / "comparison.json").read_text())["rows"]}
    r = rows["f1_xc_td"]
    assert r["ours_old"] > r["ours"] + 0.01
    text = report.main(results).read_text()
    assert "old reading (before issue 12)" in text
    t3 = {r["id"]: r for r in json.loads((results / "thesis_ch3" / "comparison.json").read_text())["rows"]}
    assert t3["sf2b_td_printed"]["ours"] < t3["sf2b_td_printed"]["ours_old"]   # printed start lands far earlier
