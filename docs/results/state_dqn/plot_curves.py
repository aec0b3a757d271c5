import csv, sys
import matplotlib; matplotlib.use("Agg")
import matplotlib.pyplot as plt
arms = [("tau1.0_n3", "tau 1.0, n 3"), ("tau0.3_n3", "tau 0.3, n 3"), ("tau0.3_n10", "tau 0.3, n 10, target 250")]
fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
for k, scen in enumerate(("filter-0", "filter-1")):
    ax = axes[k]
    for arm, label in arms:
        rows = list(csv.DictReader(open(f"docs/results/state_dqn/{arm}_curve.csv")))
        ax.plot([int(r["decisions"]) / 1e3 for r in rows], [float(r[f"{scen}_success"]) for r in rows], marker="o", label=label)
    ax.axhline({"filter-0": 0.885, "filter-1": 0.965}[scen], color="k", ls="--", label="complex rule (val. seeds)")
    ax.set_title(f"{scen}: greedy success, 50 seeds from 2,000,000")
    ax.set_xlabel("decisions (thousands)")
axes[0].set_ylabel("success")
axes[1].legend(loc="lower right", fontsize=8)
fig.tight_layout()
fig.savefig("docs/results/state_dqn/learning_curve.png", dpi=90)
