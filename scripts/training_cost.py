#!/usr/bin/env python3
"""Training cost of the shipped models, from their logs (assets/models/*.log.json): per model
the seconds spent building and caching the data plus every epoch (flow and scene-coordinate
pre-training, pose epochs), per task family and in all. A model trained after another with
the same data in one process (`train --recipe A --recipe B`, scripts/train_shipped.sh) reused
its sets: its data column names that model. The pre-training's own dataset build is not
logged, so the figures are a lower bound of the wall time (vio-vision: 466 s logged, 551 s
wall).

Usage: python3 scripts/training_cost.py   (from the project root)
"""
import glob
import json
import os


def seconds(log):
    epochs = sum(e.get("seconds", 0.0) for k in ("epochs", "flow_epochs", "scene_coord_epochs")
                 for e in (log.get(k) or []))
    return log["data"][2] + epochs


def main():
    os.chdir(os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
    families = {}
    print("| model | data s | epochs s | total s |")
    print("|---|---|---|---|")
    for path in sorted(glob.glob("assets/models/*.log.json")):
        name = os.path.basename(path)[: -len(".log.json")]
        with open(path, encoding="utf-8") as f:
            log = json.load(f)
        total = seconds(log)
        data = f"{log['data'][2]:.0f}"
        if log.get("data_from"):
            data = f"{data} (sets of {log['data_from']})"
        print(f"| {name} | {data} | {total - log['data'][2]:.0f} | {total:.0f} |")
        family = name.split("-")[0]
        families[family] = families.get(family, 0.0) + total
    print()
    for family, s in families.items():
        print(f"{family}: {s / 60:.1f} min")
    print(f"all shipped models: {sum(families.values()) / 60:.1f} min")


if __name__ == "__main__":
    main()
