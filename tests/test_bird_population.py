"""The bird-population study runs headless at a small size; its birds span Table 4-1."""

from bxopt.sweep import read_rows
from studies import bird_population


def test_bird_population_writes_rows_and_readme(tmp_path):
    out = bird_population.main(tmp_path / "pop", n=8, design={"phase[1].omega": 4.0}, workers=1, plots=False,
                               population_design=False)
    base = read_rows(out / "thesis" / "rows.csv")
    opt = read_rows(out / "optimized" / "rows.csv")
    assert len(base) == len(opt) == 8
    bad = [r for r in base + opt if r["status"] != "ok"]     # every bird has its resting posture
    assert not bad, [r["error"] for r in bad]
    assert [r["bird.size"] for r in base] == [r["bird.size"] for r in opt]        # the same birds
    assert all(0.0 <= r["bird.size"] <= 1.0 for r in base)
    assert any(a["peak.F_toe"] != b["peak.F_toe"] for a, b in zip(base, opt)
               if a["status"] == b["status"] == "ok")                            # the design is applied
    text = (out / "README.md").read_text()
    assert "| thesis machine |" in text and "| optimized design |" in text
