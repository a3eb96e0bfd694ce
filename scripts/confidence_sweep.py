#!/usr/bin/env python3
"""Sensitivity of the confidence's distinctness ramps, recomputed from bench.json rows.

Each row carries the chosen place's agreement, peak and margin and the runner-up's confirmation
(which does not depend on the ramp); the confidence is recomputed for other (MARGIN_UNSURE,
MARGIN_SURE) pairs with the formula of src/localize/confirm.rs. The choice among contenders is
not rerun (it can change with the ramp), so this is an estimate around the measured point.
(Rows written before the bench recorded the place's peak hold the chosen candidate's instead,
and recompute too low.) A row is right when its median position error is at most 10 m.

With --lead, the margin's ramp stays at the shipped one and a candidate use of the mosaic's
lead (the bench's `mosaic_lead`, recorded but not weighed by the localizer) is swept: a row with
a lead gets max(its confidence without the runner-up, agreement (0.5 when unknown) × strength ×
ramp(lead)) less the runner-up's claim × (1 − ramp(lead)). The lead changes no choice, so this
is what the localizer would report with that weighing (docs/RESULTS.md, "The mosaic's lead").

usage: scripts/confidence_sweep.py [--lead] NAME=A/bench.json[,B/bench.json...] [NAME=...]
(each NAME pools its files' rows: a split and its site-removed run, for example)
"""
import json
import sys

PEAK = (0.30, 0.55)
RAMPS = [None, (0.0, 0.2), (0.05, 0.2), (0.05, 0.25), (0.05, 0.3), (0.1, 0.25), (0.1, 0.3)]
MARGIN = (0.05, 0.25)
LEAD_RAMPS = [None, (0.0, 0.05), (0.0, 0.1), (0.02, 0.1), (0.05, 0.15), (0.05, 0.2), (0.1, 0.3)]


def ramp(v, lo, hi):
    return min(1.0, max(0.0, (v - lo) / (hi - lo)))


def claim(row, margin_ramp):
    a = row["agreement"] if row["agreement"] is not None else 0.5
    distinct = 1.0 if margin_ramp is None else ramp(row["margin"], *margin_ramp)
    return a * (0.5 + 0.5 * ramp(row["peak"], *PEAK)) * distinct


def confidence(row, margin_ramp):
    return max(0.0, claim(row, margin_ramp) - (row.get("rival") or 0.0))


def with_lead(row, lead_ramp):
    """The candidate weighing: the lead stands for the margin, and outweighs the runner-up."""
    lead = row.get("mosaic_lead")
    if lead_ramp is None or lead is None:
        return row["confidence"]
    r = ramp(lead, *lead_ramp)
    own = max(claim(row, MARGIN), claim(row, None) * r)
    return max(0.0, own - (row.get("rival") or 0.0) * (1.0 - r))


def main():
    lead = "--lead" in sys.argv
    sets = [arg.split("=", 1) for arg in sys.argv[1:] if arg != "--lead"]
    print(("| lead ramp (unsure, sure) | " if lead else "| ramp (unsure, sure) | ") + " | ".join(
        f"{n}: right ≥ 0.3 | {n}: wrong < 0.3" for n, _ in sets) + " |")
    print("|---" * (1 + 2 * len(sets)) + "|")
    # Rows without a confidence (not localized) are left out; they carry no answer to flag.
    for margin_ramp in LEAD_RAMPS if lead else RAMPS:
        score = (lambda r: with_lead(r, margin_ramp)) if lead else (lambda r: confidence(r, margin_ramp))
        cells = []
        for _, path in sets:
            rows = [r for p in path.split(",") for r in json.load(open(p))["metrics"]["rows"]
                    if r["confidence"] is not None and r["peak"] is not None]
            right = [r for r in rows
                     if r["score"] and (r["score"]["gpe_m"]["median"] or 1e9) <= 10.0]
            wrong = [r for r in rows if r not in right]
            ok_right = sum(score(r) >= 0.3 for r in right)
            ok_wrong = sum(score(r) < 0.3 for r in wrong)
            cells += [f"{ok_right} of {len(right)}", f"{ok_wrong} of {len(wrong)}"]
        name = "none" if margin_ramp is None else "%.2f, %.2f" % margin_ramp
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
