"""The model card's training-campaign sections (``navsvc card --campaign DIR --levers FILE``) on a campaign folder
written here: a tiny snapshot through :func:`model.campaign.write_snapshot`, three stretches on two machines, a
learning curve whose rows must be joined to the right stretch; a campaign that never trained; the levers file."""

from __future__ import annotations

import json

import pytest
import torch

from model import campaign
from navsvc.cli import main as navsvc_main
from navsvc.evaluation.campaign_card import _thin, campaign_lines, load_campaign, stretch_of
from navsvc.evaluation.card import _training_state, build_card
from navsvc.evaluation.ul14_eval import EvalError
from tests.navsvc.test_evaluation import fake_eval

XEON = "Intel(R) Xeon(R) Platinum 8488C, 2 CPUs"
EPYC = "AMD EPYC 7763 64-Core Processor, 2 CPUs"
VAL_HEADER = "step,samples,elapsed_s,rds,median_m,ma3,ma5,ma10,ma20,ma30,ma40,ma50\n"


def stretch(n, machine, precision, threads, steps, train_s, resumed):
    a, b = steps
    return {"stretch": n, "started_utc": f"2026-12-1{n}T08:00:00Z", "ended_utc": f"2026-12-1{n}T09:30:00Z",
            "machine": machine, "cpu_capability": "AVX512", "precision": precision, "threads": threads,
            "device": "cpu", "start_step": a, "end_step": b, "start_samples": 16 * a, "end_samples": 16 * b,
            "train_s": train_s, "samples_per_s": round(16 * (b - a) / train_s, 3), "resumed_from": resumed}


@pytest.fixture
def camp(tmp_path):
    folder = tmp_path / "campaign" / "osfpi_s"
    cfg = {"arch": "osfpi_s", "model_kwargs": {}, "val_map": "/data/val/swiss_susch.tif", "val_pairs": 64,
           "profile": "hard", "steps": 1000, "minutes": None, "out_dir": "@campaign_osfpi_s", "threads": 1}
    state = {"config": cfg, "model": {"head.weight": torch.ones(2, 3), "head.count": torch.tensor(3)},
             "step": 400, "samples": 6400, "elapsed_s": 1400.0}
    campaign.write_snapshot(folder, state)
    campaign.write_stretches(folder / "stretches.csv", [
        stretch(1, XEON, "bf16", 1, (0, 200), 500.0, "scratch"),
        stretch(2, EPYC, "fp32", 2, (200, 300), 400.0, "snapshot"),
        stretch(3, XEON, "bf16", 1, (300, 400), 500.0, "snapshot")])
    (folder / "val.csv").write_text(VAL_HEADER + "".join(
        f"{s},{16 * s},{3.5 * s},{rds},20,0,0,{ma10},0,0,0,0\n"
        for s, rds, ma10 in [(0, 14.0, 0.1), (100, 30.0, 0.2), (200, 41.5, 0.3), (300, 38.0, 0.3),
                             (400, 47.25, 0.4)]))
    return folder


def untrained(tmp_path, note: str | None):
    folder = tmp_path / "campaign" / ("osfpi" if note else "osfpi_nonote")
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps({"arch": "osfpi", "steps": 1000}))
    if note:
        (folder / "NOTE.md").write_text(note)
    return folder


def test_val_rows_join_the_stretch_that_reached_their_step(camp):
    c = load_campaign(camp)
    assert c.arch == "osfpi_s" and c.counters == {"step": 400, "samples": 6400, "elapsed_s": 1400.0}
    assert [stretch_of(r["step"], c.stretches)["stretch"] for r in c.curve] == [1, 1, 1, 2, 3]
    assert stretch_of(500, c.stretches) is None


def test_campaign_section_and_curve_png(camp, tmp_path):
    note = "The published osfpi needs a GPU; none was lent to this task."
    out = tmp_path / "card"
    text = "\n".join(campaign_lines([camp, untrained(tmp_path, note), untrained(tmp_path, None)], out))
    assert (out / "campaign_curve.png").stat().st_size > 1000 and "](campaign_curve.png)" in text
    trained, osfpi, nonote = text.split("## Training campaign: ")[1:]
    # the stretches table: both machines, pairs in the stretch, pairs seen at its end, resumed from
    row2 = f"| 2 | 2026-12-12 08:00 – 09:30 | {EPYC}; AVX512 | fp32 | 2 | 1,600 | 4.00 | 4,800 | snapshot |"
    row1 = f"| 1 | 2026-12-11 08:00 – 09:30 | {XEON}; AVX512 | bf16 | 1 | 3,200 | 6.40 | 3,200 | scratch |"
    assert row1 in trained and row2 in trained
    # curve rows labelled with the stretch (and so the machine) that reached them; the best in bold
    assert "| 3,200 | 200 | 0.19 | 41.5 | 20.0 | 30 | 1 · Xeon 8488C 2c bf16 1t |" in trained
    assert "| 4,800 | 300 | 0.29 | 38.0 | 20.0 | 30 | 2 · EPYC 7763 2c fp32 2t |" in trained
    assert "| 6,400 | 400 | 0.39 | **47.2** | 20.0 | 40 | 3 · Xeon 8488C 2c bf16 1t |" in trained
    # totals: pairs seen, hours, per machine kind the median samples/s (Xeon: stretches at 6.4 and 3.2 pairs/s)
    assert "pairs seen: **6,400** (400 steps of 1,000 planned, 40 %), 0.39 h" in trained
    assert "| Xeon 8488C 2c bf16 1t | 2 | 4,800 | 0.28 | 4.80 |" in trained
    assert "| EPYC 7763 2c fp32 2t | 1 | 1,600 | 0.11 | 4.00 |" in trained
    assert "3 stretches on 2 machine kinds" in trained
    assert "last RDS **47.2**" in trained and "+32.5 vs always-centre (RDS 14.7)" in trained
    assert "+37.9 vs uniform random (RDS 9.4)" in trained
    # never trained: said so, with the folder's reason, or that none is given
    assert osfpi.startswith("osfpi\n") and "**Not trained yet**" in osfpi and note in osfpi
    assert "**Not trained yet**" in nonote and "No `NOTE.md` in the folder" in nonote


def test_thinning_keeps_first_last_best_and_at_most_25_rows():
    idx = _thin(300, {0, 299, 17, 150})
    assert len(idx) <= 25 and {0, 299, 17, 150} <= set(idx)
    assert _thin(10, {0, 9}) == list(range(10))


def test_card_cli_with_campaign_as_train_run_and_levers(camp, tmp_path):
    evals = []
    for loc, var in [("osfpi", ("offset", "no_offset")), ("ncc", ("default",)), ("sift", ("default",))]:
        p = tmp_path / f"{loc}.json"
        p.write_text(json.dumps(fake_eval(loc, "susch_hard", [40, 30], var)))
        evals.append(p)
    # --train-run takes a campaign folder: the counters come from snapshot.pt
    st = _training_state(camp, None)
    assert st["source"].endswith("snapshot.pt") and (st["step"], st["samples"]) == (400, 6400)
    assert "400 steps, 6,400 pairs seen" in build_card([json.loads(p.read_text()) | {"_path": str(p)}
                                                        for p in evals], camp)
    levers = tmp_path / "levers.md"
    levers.write_text("| lever | pairs/s |\n|---|---|\n| bf16 on AMX | 6.2 (fp32 4.1) |\n")
    out = tmp_path / "card" / "MODEL_CARD.md"
    assert navsvc_main(["card", "--evals", *map(str, evals), "--train-run", str(camp), "--campaign", str(camp),
                        "--levers", str(levers), "--weights", str(camp / "snapshot.pt"), "--out", str(out)]) == 0
    text = out.read_text()
    assert f"--campaign {camp} --levers {levers}" in text and "## Training campaign: osfpi_s" in text
    assert "## Levers tried" in text and f"Included verbatim from `{levers}`" in text
    assert "| bf16 on AMX | 6.2 (fp32 4.1) |" in text
    assert "are this snapshot's state" in text and (out.parent / "campaign_curve.png").is_file()


def test_bad_campaign_folders_name_the_value(camp, tmp_path):
    with pytest.raises(EvalError, match="nowhere"):
        load_campaign(tmp_path / "nowhere")
    (camp / "val.csv").write_text(VAL_HEADER + "100,1600,350,abc,20,0,0,0.2,0,0,0,0\n")
    with pytest.raises(EvalError, match="rds='abc'"):
        load_campaign(camp)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(EvalError, match="not a campaign folder"):
        load_campaign(empty)
