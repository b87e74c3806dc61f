"""Matplotlib figures (Agg backend, imported lazily: the ``plot`` extra)."""

from __future__ import annotations

import numpy as np


def pyplot():
    """matplotlib.pyplot on the Agg backend (an ImportError naming the ``plot`` extra)."""
    try:
        import matplotlib
    except ImportError as e:  # pragma: no cover
        raise ImportError("plots need matplotlib: pip install 'coopnav[plot]'") from e
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path) -> None:
    """Lay out, write (120 dpi) and close a figure."""
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    pyplot().close(fig)


def plot_tracks(truth: np.ndarray, estimates: dict[str, np.ndarray], path, title: str = "") -> None:
    """Fig. 2 style: true and estimated x-y tracks of every vehicle of one run.

    ``truth`` (K+1, N, 3); ``estimates`` {label: (K+1, N, 3)}.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 6))
    N = truth.shape[1]
    styles = ["--", ":", "-.", (0, (5, 1, 1, 1))]
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for n in range(N):
        c = colors[n % len(colors)]
        label = "CAUV" if n == 0 else f"FAUV{n}"
        ax.plot(truth[:, n, 0], truth[:, n, 1], "-", color=c, lw=1.8, label=f"{label} true")
        ax.plot(truth[0, n, 0], truth[0, n, 1], "o", color=c, ms=5)
        for i, (name, est) in enumerate(estimates.items()):
            ax.plot(est[:, n, 0], est[:, n, 1], linestyle=styles[i % len(styles)], color=c,
                    lw=1.0, alpha=0.85, label=f"{label} {name}")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=2, loc="best")
    _save(fig, path)


def plot_table1(algos: dict, path, runs: int) -> None:
    """Bar chart of Table I: measured mean CAUV error (95 % CI) beside the paper's."""
    plt = pyplot()
    names = list(algos)
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(max(8.0, 0.8 * len(names)), 4.3))
    m = [algos[n]["mean_error_m"] for n in names]
    ci = [algos[n].get("ci95_m") or 0.0 for n in names]
    ax.bar(x - 0.2, m, 0.4, yerr=ci, capsize=3, label=f"coopnav ({runs} runs)")
    paper = [algos[n].get("paper_mean_error_m") for n in names]
    ax.bar(x + 0.2, [p if p is not None else 0.0 for p in paper], 0.4, label="paper",
           color="0.6")
    for i, p in enumerate(paper):
        if p is None:
            ax.text(x[i] + 0.2, 0.1, "n/a", ha="center", va="bottom", fontsize=7)
    ax.set_xticks(x, names, rotation=30, ha="right")
    ax.set_ylabel("mean CAUV error, eq. 7 [m]")
    ax.set_title("Table I: 4 AUVs, 300 s, observation time 5 s, no GPS")
    ax.legend()
    ax.grid(axis="y", alpha=0.3)
    _save(fig, path)


def plot_sweep(sweep: dict, path, which: str = "cauv", title: str = "") -> None:
    """Error against observation time for every estimator (with 95 % CI bands)."""
    plt = pyplot()
    t = np.array(sweep["observation_times"])
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for n, c in sweep["curves"].items():
        y = np.array(c[which])
        e = np.array(c[f"{which}_ci95"], float)
        ax.plot(t, y, "o-", ms=3, label=n)
        ax.fill_between(t, y - e, y + e, alpha=0.15)
    ax.set_xlabel("observation time [s]")
    ax.set_ylabel(f"mean {which.upper()} error [m]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    _save(fig, path)


def plot_fig4(sweep: dict, path) -> None:
    """Fig. 4: (a) CAUV and FAUV error vs observation time; (b) FAUV curve shifted."""
    plt = pyplot()
    t = np.array(sweep["observation_times"])
    k = sweep["n_auvs"] - 1
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for n, c in sweep["curves"].items():
        (line,) = axes[0].plot(t, c["cauv"], "o-", ms=3, label=f"{n} CAUV")
        axes[0].plot(t, c["fauv"], "s--", ms=3, color=line.get_color(), label=f"{n} FAUV")
        axes[1].plot(t, c["cauv"], "o-", ms=3, color=line.get_color(), label=f"{n} CAUV")
        axes[1].plot(t * k, c["fauv"], "s--", ms=3, color=line.get_color(),
                     label=f"{n} FAUV, time x{k}")
    axes[0].set_title("(a) mean error vs observation time")
    axes[1].set_title(f"(b) FAUV curves shifted by {k} (the paper's claim)")
    for ax in axes:
        ax.set_xlabel("observation time [s]")
        ax.set_ylabel("mean error [m]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[1].set_xlim(0, t[-1])
    _save(fig, path)


def plot_xerror(r: dict, path, title: str = "", vehicles=(0,)) -> None:
    """Figs. 5-8: x error of one run with the filter's +-3 sigma region."""
    plt = pyplot()
    t = np.array(r["times"])
    fig, axes = plt.subplots(len(vehicles), 1, figsize=(8, 3.2 * len(vehicles)), squeeze=False)
    for ax, v in zip(axes[:, 0], vehicles):
        d = r[f"vehicle_{v}"]
        s3 = np.array(d["three_sigma"])
        ax.fill_between(t, -s3, s3, color="C0", alpha=0.2, label=r"$\pm 3\sigma_x$")
        ax.plot(t, d["x_error"], "C3", lw=1, label="x error")
        ax.axhline(0, color="k", lw=0.5)
        name = "CAUV" if v == 0 else f"FAUV{v}"
        ax.set_ylabel(f"{name} x error [m]")
        ax.set_title(f"{name}: {100 * d['inside_3sigma_fraction']:.0f}% of steps inside "
                     f"3 sigma", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(title)
    _save(fig, path)


def plot_nees_per_slot(rep: dict, path, key: str = "cauv_pose_anees_per_slot",
                       bounds_key: str = "pose_3dof", ylabel: str = "CAUV pose ANEES (3 dof)"
                       ) -> None:
    """Per-slot average NEES of every estimator with the 95 % chi-square band (log scale)."""
    plt = pyplot()
    lo, hi = rep["bounds_95"][bounds_key]
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for i, (n, r) in enumerate(rep["estimators"].items()):
        y = np.asarray(r.get(key) or [], float)
        if y.size == 0 or not np.all(np.isfinite(y)):
            continue
        t = rep["observation_time"] * np.arange(1, y.size + 1)
        ax.plot(t, y, lw=1.2, label=n, color=plt.cm.tab10(i % 10), ls="-" if i < 7 else "--")
    ax.axhspan(lo, hi, color="0.85", zorder=0, label=f"95% bounds [{lo:.2f}, {hi:.2f}]")
    ax.set_yscale("log")
    ax.set_xlabel("time [s] (slot ends)")
    ax.set_ylabel(ylabel)
    ax.set_title(f"{rep['preset']}: per-slot ANEES over {rep['runs']} runs")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=2, loc="best")
    _save(fig, path)
