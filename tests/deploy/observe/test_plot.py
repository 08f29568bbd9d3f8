"""`lanebus plot`: curves drawn from archives written with the project's ArchiveWriter from wire Metrics messages."""

from __future__ import annotations

import json

import pytest
from PIL import Image

from lanebus.common.archive.mcap_file import ArchiveWriter
from lanebus.common.archive.run_folder import ARCHIVE_NAME
from lanebus.common.bus import keys, wire
from lanebus.deploy.cli.commands import main
from lanebus.deploy.observe.plot import PlotError, load_run, plot_archives, run_labels

T0 = 1_765_000_000_000_000_000  # ns


def learner_values(i: int, scale: float) -> dict[str, float]:
    return {"learner/env_steps": 100.0 * i, "charts/mean_return": scale * i, "charts/crash_rate": 1.0 / (1 + i),
            "losses/td_loss": 2.0 / (1 + i), "policy/lag_mean": 0.5, "ingest/rollouts": 4.0 * i,
            "learner/updates": 90.0 * i}


def write_run(path, run: str, n: int = 40, scale: float = 1.0, config: bool = True) -> None:
    """An archive of ``n`` learner metrics messages (one a second) and an actor's per-episode returns between."""
    meta = {"config": {"json": json.dumps({"run": run, "algo": "dqn"})}} if config else {}
    with ArchiveWriter(path, metadata=meta) as w:
        for i in range(n):
            t = T0 + i * 1_000_000_000
            w.add(keys.metrics(run, "learner", 0),
                  wire.encode(wire.Metrics(role="learner", id=0, wall_time=t / 1e9, values=learner_values(i, scale))), t)
            w.add(keys.metrics(run, "actor", 0),
                  wire.encode(wire.Metrics(role="actor", id=0, wall_time=t / 1e9,
                                           values={"charts/episodic_return": 10.0 + i})), t + 500_000_000)
            w.add(keys.weights(run), wire.encode(wire.Weights(version=i, algo="dqn")), t + 1)  # not a metric


@pytest.fixture
def two_runs(tmp_path):
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    write_run(a, "alpha", scale=1.0)
    write_run(b, "beta", scale=0.5, n=30)
    return a, b


def _axis(fig, title: str):
    return next(ax for ax in fig.axes if ax.get_visible() and ax.get_title() == title)


def test_default_panels_hold_the_runs_metrics(two_runs, tmp_path):
    a, _ = two_runs
    out = tmp_path / "curves.png"
    fig = plot_archives([a], out)
    titles = [ax.get_title() for ax in fig.axes if ax.get_visible()]
    assert titles == ["mean return of the last 20 episodes against env steps",
                      "mean return of the last 20 episodes against wall time",
                      "crash rate against env steps", "crash rate against wall time", "loss against env steps",
                      "throughput against wall time", "policy lag against env steps"]
    (line,) = _axis(fig, titles[0]).get_lines()
    assert line.get_label() == "alpha"
    assert list(line.get_xdata()) == [100.0 * i for i in range(40)]
    assert list(line.get_ydata()) == [float(i) for i in range(40)]
    (line,) = _axis(fig, titles[1]).get_lines()
    assert list(line.get_xdata()) == [float(i) for i in range(40)]  # seconds since the first metrics message
    (line,) = _axis(fig, "loss against env steps").get_lines()
    assert line.get_ydata()[3] == pytest.approx(0.5)
    (line,) = _axis(fig, "throughput against wall time").get_lines()
    assert list(line.get_ydata()) == pytest.approx([100.0] * len(line.get_ydata()))  # 100 env steps/s, 10-s windows
    assert list(line.get_xdata())[0] == 5.0  # the first window that is half full
    (line,) = _axis(fig, "policy lag against env steps").get_lines()
    assert list(line.get_ydata()) == pytest.approx([0.5] * 40)
    assert out.is_file() and out.stat().st_size > 20_000
    with Image.open(out) as png:
        assert png.format == "PNG" and png.size[0] > 1000 and png.size[1] > 1000
        assert len(png.convert("L").getcolors(1 << 16)) > 20  # drawn on, not a blank canvas


def test_two_runs_share_the_axes_with_a_legend_of_two(two_runs, tmp_path):
    fig = plot_archives(list(two_runs), tmp_path / "two.png")
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["alpha", "beta"]
    assert run_labels(fig) == ["alpha", "beta"]
    lines = fig.axes[0].get_lines()
    assert [line.get_label() for line in lines] == ["alpha", "beta"]
    assert list(lines[1].get_ydata())[:3] == [0.0, 0.5, 1.0]
    assert len(lines[1].get_xdata()) == 30


def test_metric_by_name_from_the_actors_on_the_learners_env_steps(two_runs, tmp_path):
    a, _ = two_runs
    out = tmp_path / "episodes.png"
    assert main(["plot", str(a), "-o", str(out), "--metric", "charts/episodic_return", "--x", "steps",
                 "--quiet"]) == 0
    fig = plot_archives([a], None, metrics=["charts/episodic_return", "losses/td_loss"], x="steps")
    assert [ax.get_ylabel() for ax in fig.axes] == ["charts/episodic_return", "losses/td_loss"]
    (line,) = fig.axes[0].get_lines()
    assert list(line.get_ydata()) == [10.0 + i for i in range(40)]
    # an episode half a second after learner message i happened at the learner's count of message i
    assert list(line.get_xdata()) == [100.0 * i for i in range(40)]
    assert out.is_file() and out.stat().st_size > 10_000


def test_one_panel_is_the_readmes_figure(tmp_path):
    folder = tmp_path / "dqn-20k-20261214-163214"
    folder.mkdir()
    write_run(folder / ARCHIVE_NAME, "dqn-20k")
    (folder / "summary.json").write_text(json.dumps({"eval": [
        {"policy": "dqn (greedy)", "mean_return": 30.9}, {"policy": "always-stay", "mean_return": 27.36},
        {"policy": "always-left", "mean_return": 25.56}, {"policy": "expert", "mean_return": 31.41}]}))
    fig = plot_archives([folder], tmp_path / "one.png", metrics=["charts/mean_return"], x="steps",
                        title="lane switching: mean return of the last 20 episodes")
    (ax,) = fig.axes
    assert ax.get_title() == "lane switching: mean return of the last 20 episodes"
    assert [t.get_text() for t in ax.get_legend().get_texts()] == [
        "dqn-20k", "expert (eval 31.41)", "always-stay, the best constant (eval 27.36)"]
    assert tuple(fig.get_size_inches()) == (8, 4.5)


def test_unknown_metric_names_the_ones_there_are(two_runs, tmp_path, capsys):
    a, b = two_runs
    with pytest.raises(PlotError, match=r"'charts/nope'.*charts/episodic_return, charts/mean_return"):
        plot_archives([a, b], tmp_path / "x.png", metrics=["charts/nope"])
    with pytest.raises(SystemExit) as exc:
        main(["plot", str(a), "-o", str(tmp_path / "x.png"), "--metric", "charts/nope", "--quiet"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "lanebus: error: --metric 'charts/nope'" in err and "losses/td_loss" in err
    assert not (tmp_path / "x.png").exists()


def test_a_missing_archive_is_an_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["plot", str(tmp_path / "nowhere"), "-o", str(tmp_path / "x.png")])
    assert exc.value.code == 2 and "does not exist" in capsys.readouterr().err


def test_run_name_without_config_metadata_comes_from_the_keys(tmp_path):
    path = tmp_path / "bare.mcap"
    write_run(path, "keyed", n=5, config=False)
    run = load_run(path)
    assert run.name == "keyed" and len(run.learner) == 5 and len(run.by_publisher["actor/0"]) == 5


def write_seed_run(folder, run: str, seed: int, scale: float, n: int = 40, gamma: float = 0.99,
                   offset: float = 0.0, summary: list | None = None) -> None:
    """A run folder: an archive whose config metadata differs from its siblings' in ``seed`` (and ``run``,
    ``out``), the learner's return ``scale * i + offset`` at env steps 100 i, and a summary.json if given."""
    folder.mkdir()
    config = {"run": run, "seed": seed, "out": str(folder.parent), "algo": "dqn", "dqn": {"gamma": gamma}}
    with ArchiveWriter(folder / ARCHIVE_NAME, metadata={"config": {"json": json.dumps(config)}}) as w:
        for i in range(n):
            t = T0 + i * 1_000_000_000
            values = {"learner/env_steps": 100.0 * i, "charts/mean_return": scale * i + offset}
            w.add(keys.metrics(run, "learner", 0),
                  wire.encode(wire.Metrics(role="learner", id=0, wall_time=t / 1e9, values=values)), t)
    if summary is not None:
        (folder / "summary.json").write_text(json.dumps({"eval": summary}))


EVAL = [{"policy": "dqn (greedy)", "mean_return": 30.0}, {"policy": "always-stay", "mean_return": 27.0},
        {"policy": "always-left", "mean_return": 25.0}, {"policy": "expert", "mean_return": 31.0},
        {"policy": "farthest-gap", "mean_return": 29.0}, {"policy": "guard-decides", "mean_return": 33.5},
        {"policy": "planner", "mean_return": 38.25}, {"policy": "random", "mean_return": 12.0}]


@pytest.fixture
def seeds(tmp_path):
    """Three runs of one config (seeds 0, 1, 2; returns 1.0 i, 0.5 i + 4, 2.0 i - 3, the third 10 steps
    shorter) and one of another (gamma 0.9)."""
    folders = [tmp_path / f"seeds-{s}" for s in range(3)] + [tmp_path / "gamma-0"]
    write_seed_run(folders[0], "seeds-0", 0, 1.0, summary=EVAL)
    write_seed_run(folders[1], "seeds-1", 1, 0.5, offset=4.0, summary=EVAL)
    write_seed_run(folders[2], "seeds-2", 2, 2.0, offset=-3.0, n=30, summary=EVAL)
    write_seed_run(folders[3], "gamma-0", 0, 0.25, gamma=0.9)
    return folders


def _runs_at(xs, scales_offsets):
    return [[a * (x / 100.0) + b for x in xs] for a, b in scales_offsets]


def test_runs_that_differ_only_in_seed_are_one_mean_line_in_its_band(seeds, tmp_path):
    out = tmp_path / "band.png"
    fig = plot_archives(seeds, out, metrics=["charts/mean_return"], x="steps", band=True)
    (ax,) = fig.axes
    mean, other = [line for line in ax.get_lines() if line.get_gid() != "lanebus-reference"]
    assert mean.get_label() == "seeds (3 runs, mean, 95% bootstrap CI)"
    assert other.get_label() == "gamma-0"  # a different config: its own group, drawn as its run
    assert list(other.get_ydata()) == [0.25 * i for i in range(40)]
    xs = list(mean.get_xdata())
    assert xs[0] == 0.0 and xs[-1] == pytest.approx(2900.0)  # only where all three have points
    runs = _runs_at(xs, [(1.0, 0.0), (0.5, 4.0), (2.0, -3.0)])
    assert list(mean.get_ydata()) == pytest.approx([sum(ys) / 3 for ys in zip(*runs)])
    (band,) = ax.collections
    vx, vy = band.get_paths()[0].vertices.T
    at = _runs_at(vx, [(1.0, 0.0), (0.5, 4.0), (2.0, -3.0)])
    low, high = [min(v) for v in zip(*at)], [max(v) for v in zip(*at)]
    assert all(lo - 1e-9 <= y <= hi + 1e-9 for y, lo, hi in zip(vy, low, high))
    end = [y for x, y in zip(vx, vy) if x == pytest.approx(2900.0)]
    assert max(end) - min(end) > 10  # a band, not a line: at 2900 steps the runs are at 18.5, 29 and 55
    start = [y for x, y in zip(vx, vy) if x == 0.0]
    assert max(start) - min(start) < max(end) - min(end)  # and it widens as they spread apart
    assert run_labels(fig) == ["seeds (3 runs, mean, 95% bootstrap CI)", "gamma-0"]
    assert out.is_file() and out.stat().st_size > 10_000


def test_without_band_every_seed_is_its_own_line(seeds, tmp_path):
    fig = plot_archives(seeds, None, metrics=["charts/mean_return"], x="time", references=False)
    assert [line.get_label() for line in fig.axes[0].get_lines()] == ["seeds-0", "seeds-1", "seeds-2", "gamma-0"]
    assert not fig.axes[0].collections


def test_the_band_is_drawn_against_wall_time_too_and_from_the_cli(seeds, tmp_path):
    out = tmp_path / "cli.png"
    assert main(["plot", "--band", *map(str, seeds[:3]), "-o", str(out), "--quiet"]) == 0
    fig = plot_archives(seeds[:3], None, band=True)
    return_axes = [ax for ax in fig.axes if ax.get_title().startswith("mean return")]
    assert len(return_axes) == 2
    for ax in return_axes:
        assert len(ax.collections) == 1
        (mean,) = [line for line in ax.get_lines() if line.get_gid() != "lanebus-reference"]
        assert mean.get_ydata()[-1] == pytest.approx((29 + (0.5 * 29 + 4) + (2 * 29 - 3)) / 3)
    assert out.is_file()


def test_runs_named_alike_with_different_configs_are_told_apart_by_their_difference(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    write_seed_run(a, "exp", 0, 1.0)
    write_seed_run(b, "exp", 0, 0.5, gamma=0.9)
    fig = plot_archives([a, b], None, metrics=["charts/mean_return"], x="steps", band=True)
    assert [line.get_label() for line in fig.axes[0].get_lines()] == ["dqn.gamma=0.99", "dqn.gamma=0.9"]


def test_reference_lines_are_the_planner_the_best_rule_the_expert_and_the_best_constant(seeds, tmp_path):
    fig = plot_archives(seeds[:3], None, metrics=["charts/mean_return"], x="steps", band=True)
    refs = {line.get_label(): line.get_ydata()[0] for line in fig.axes[0].get_lines()
            if line.get_gid() == "lanebus-reference"}
    assert refs == {"planner (eval 38.25)": 38.25, "best rule: guard-decides (eval 33.50)": 33.5,
                    "expert (eval 31.00)": 31.0, "always-stay, the best constant (eval 27.00)": 27.0}


def test_an_expert_that_beats_every_rule_is_the_best_rule_once(tmp_path):
    folder = tmp_path / "one"
    write_seed_run(folder, "one", 0, 1.0, summary=[{"policy": "expert", "mean_return": 31.0},
                                                    {"policy": "farthest-gap", "mean_return": 29.0},
                                                    {"policy": "always-right", "mean_return": 20.0}])
    fig = plot_archives([folder], None, metrics=["charts/mean_return"], x="steps")
    assert [line.get_label() for line in fig.axes[0].get_lines()] == [
        "one", "best rule: expert (eval 31.00)", "always-right, the best constant (eval 20.00)"]


def test_without_config_metadata_the_run_folders_config_json_groups_the_runs(tmp_path):
    folders = [tmp_path / f"bare-{s}" for s in range(2)]
    for s, folder in enumerate(folders):
        folder.mkdir()
        write_run(folder / ARCHIVE_NAME, "bare", n=20, scale=1.0 + s, config=False)
        (folder / "config.json").write_text(json.dumps({"run": "bare", "seed": s, "algo": "dqn"}))
    fig = plot_archives(folders, None, metrics=["charts/mean_return"], x="steps", band=True)
    (mean,) = fig.axes[0].get_lines()
    assert mean.get_label() == "bare (2 runs, mean, 95% bootstrap CI)"
    assert mean.get_ydata()[-1] == pytest.approx(1.5 * 19)
