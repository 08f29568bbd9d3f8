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
