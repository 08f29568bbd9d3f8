"""``lanebus replay``: archived messages back onto the bus, as they first crossed it.

Every message goes out with its payload bytes unchanged, on its channel's key, in log-time order across
the given files, at the recorded pace (``--speed X``: X times faster; 0: as fast as the bus takes them),
reliable and blocking, so nothing is dropped: a recorder, a learner or any subscriber takes the stream
as it took the live run's. ``--run NEW`` rewrites the run segment of every key; ``--topics`` and
``--start``/``--end`` pick what goes; the raw ``#rejected`` channels (payloads the recorder could not
decode) stay out unless ``--rejected true``. Unfinished archives (a killed recorder's) replay too; a
truncated or corrupt one is refused before anything is sent.

    result = replay(["runs/local-.../archive.mcap"], ReplayConfig(speed=0, run="again"))
    print(result.format())
"""

from __future__ import annotations

import heapq
import math
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

from tqdm import tqdm

from lanebus.common.archive.mcap_file import ArchivedMessage, ArchiveError, channel_counts, check_archive, read_messages
from lanebus.common.archive.pieces import archive_pieces
from lanebus.common.bus import keys
from lanebus.common.bus.access import may_put
from lanebus.common.bus.credentials import Credential, RunCredentials, credentials_dir
from lanebus.common.bus.session import Bus, BusError
from lanebus.common.config import BusConfig
from lanebus.common.config.options import ConfigError, check_ranges, from_dict, option, overrides_from_args

__all__ = ["ReplayConfig", "ReplayResult", "replay", "replay_config"]


@dataclass(frozen=True)
class ReplayConfig:
    speed: float = option(1.0, "1 keeps the recorded pace, X plays X times faster, 0 as fast as the bus takes "
                               "them (also --fast)", at_least=0)
    run: str = option("", "publish under this run name: the run segment of every key (lanebus/<run>/...) is "
                          "rewritten (empty: the run each message was recorded under)")
    topics: str = option("", "only these channel families, comma-separated, from "
                             f"{', '.join(keys.FAMILIES)} (empty: all)")
    start: float = option(0.0, "skip what came before this many seconds after the archive's first message "
                               "(of all the files given)", at_least=0)
    end: float = option(math.inf, "stop at this many seconds after the archive's first message (inf: at its "
                                  "last)", at_least=0)
    rejected: bool = option(False, "also publish the raw #rejected channels (payloads the recorder refused: "
                                   "undecodable, or from an actor id the run does not accept), on their family's "
                                   "key, lanebus/<run>/<family>: the archive does not keep a refused payload's key")
    bus: BusConfig = option(BusConfig(), "Zenoh wiring")

    def __post_init__(self):
        check_ranges(self)
        unknown = sorted(set(self.families) - set(keys.FAMILIES))
        if unknown:
            raise ConfigError(f"--topics: {unknown[0]!r} is not a channel family; choose from {list(keys.FAMILIES)}")
        if self.run:
            try:
                keys.validate_run_name(self.run)
            except ValueError as exc:
                raise ConfigError(f"--run: {exc}") from None
        if self.end <= self.start:
            raise ConfigError(f"--end {self.end:g} must be after --start {self.start:g}")

    @property
    def families(self) -> tuple[str, ...]:
        return tuple(t for t in self.topics.replace(",", " ").split() if t)


def replay_config(args) -> ReplayConfig:
    """The replay flags of the command line; ConfigError, FileNotFoundError or ArchiveError (all ValueErrors
    but the second) name what is wrong, before anything is sent."""
    given = overrides_from_args(args)
    cfg = from_dict(ReplayConfig, given)
    if args.fast:
        if "speed" in given and cfg.speed != 0:
            raise ConfigError(f"--fast and --speed {cfg.speed:g} disagree: --fast is --speed 0")
        cfg = replace(cfg, speed=0.0)
    for source in args.archives:
        if not Path(source).exists():
            raise FileNotFoundError(f"archive {str(source)!r} does not exist")
    args.archives = archive_files(args.archives)  # run folders and indexes: their pieces
    for path in args.archives:
        if not Path(path).is_file():
            raise FileNotFoundError(f"archive {str(path)!r} does not exist")
        check_archive(path)
    return cfg


@dataclass
class ReplayResult:
    files: int
    target: str
    run: str
    speed: float
    published: Counter[str] = field(default_factory=Counter)  # per family
    skipped: Counter[str] = field(default_factory=Counter)  # per reason
    wall_s: float = 0.0
    archive_s: float = 0.0  # the span of log time replayed

    def format(self) -> str:
        pace = "as fast as possible" if self.speed == 0 else f"speed {self.speed:g}"
        under = f"as run {self.run}" if self.run else "under their recorded run names"
        files = f"{self.files} archive{'s' if self.files != 1 else ''}"
        head = (f"replayed {sum(self.published.values())} messages from {files} onto {self.target} {under}, "
                f"{pace}: {self.wall_s:.2f} s for {self.archive_s:.2f} s of archive")
        lines = [head]
        lines += [f"  {family:<12} {n:>9}" for family, n in sorted(self.published.items())]
        if self.skipped:
            lines.append("skipped: " + "; ".join(f"{n} {why}" for why, n in sorted(self.skipped.items())))
        return "\n".join(lines)


def _credential(bus: BusConfig) -> tuple[Credential | None, str]:
    """What replay presents to the router, and the run those credentials belong to: the run's replay user, since
    it publishes every kind of data (``$LANEBUS_ROLE_CREDENTIALS`` if it is that user's file, else the replay file
    of the run this user started there). None
    where lanebus adds no credentials (a config file, --bus.auth false, a router without them). BusError
    if only the monitor user is to be found: a run's router lets it publish nothing."""
    if bus.config_file or not bus.auth:
        return None, ""
    found = RunCredentials.find_replay(bus.connect)
    if found is not None:
        return found
    if RunCredentials.find(bus.connect) is not None:
        raise BusError(f"the router at {bus.connect} would refuse every message: the credentials here for it are "
                       f"the run's monitor user's, which may publish nothing; replay needs the run's replay user "
                       f"(set $LANEBUS_ROLE_CREDENTIALS to the run's *.replay.json, which `lanebus train` writes in "
                       f"{credentials_dir()} for the user who started it)")
    return None, ""


def archive_files(sources: list[str]) -> list[str]:
    """The .mcap files ``sources`` name: a file as it is; a run folder or an archive index, every piece of
    its archive in order (common/archive/pieces.py). Each file once."""
    files: list[str] = []
    for source in sources:
        if Path(source).is_dir() or str(source).endswith(".json"):
            found = [str(p.path) for p in archive_pieces(source) if p.state != "missing"]
        else:
            found = [str(source)]
        files += [f for f in found if f not in files]
    return files


def _merged(paths: list[str]) -> Iterator[ArchivedMessage]:
    """Every message of every file, merged by log time (each file read in its writer's order)."""
    return heapq.merge(*(read_messages(p, strict=True) for p in paths), key=lambda m: m.log_time_ns)


def _target(topic: str, cfg: ReplayConfig) -> tuple[str, str] | str:
    """(key, family) to publish a message of channel ``topic`` on, or why it stays out."""
    rejected = topic.endswith(keys.REJECTED_SUFFIX)
    if rejected:
        if not cfg.rejected:
            return "raw #rejected (--rejected true publishes them)"
        topic = topic.removesuffix(keys.REJECTED_SUFFIX)
    try:
        family = keys.family(topic)
        key = keys.with_run(topic, cfg.run) if cfg.run else topic
    except ValueError:
        return "raw #rejected of no run (lanebus/unknown)" if rejected else "on channels that are not lanebus keys"
    if cfg.families and family not in cfg.families:
        return "of other families (--topics)"
    return key, family


def _refusal(family: str, live_run: str) -> str:
    """Why the live run's router refuses the replay user's ``family`` messages (common/bus/access.py)."""
    if family == "control":
        return f"control (the router of the live run {live_run} lets only its launcher publish on {keys.control(live_run)})"
    return (f"{family} (the router of the live run {live_run} lets only its learner publish on {family}: "
            f"replayed, it would steer the live actors; --run NEW replays under another name)")


def _total(paths: list[str], cfg: ReplayConfig) -> int | None:
    """How many messages will be handled, from finished files' summaries (None when a file has none, or a
    time range makes the count unknowable without reading)."""
    if cfg.start > 0 or cfg.end < math.inf:
        return None
    total = 0
    for path in paths:
        counts = channel_counts(path)
        if counts is None:
            return None
        total += sum(n for topic, n in counts.items() if isinstance(_target(topic, cfg), tuple))
    return total


def replay(paths: list[str], cfg: ReplayConfig, progress: bool = True) -> ReplayResult:
    """Publish the messages of ``paths`` (checked with :func:`replay_config` or ``check_archive``) onto
    ``cfg.bus.connect``; returns what was published per family and what was skipped, and why."""
    credential, live_run = _credential(cfg.bus)
    result = ReplayResult(len(paths), cfg.bus.connect, cfg.run, cfg.speed)
    try:
        # no shared memory: a burst's big payloads would be lost to a slow local subscriber once replay leaves
        bus = Bus(cfg.bus, cfg.run or "replay", "replay", token=False, credentials=credential, shared_memory=False)
    except BusError as exc:
        hint = "" if credential else (f"; no replay credentials for it were found ($LANEBUS_ROLE_CREDENTIALS, "
                                      f"{credentials_dir()}), and replay publishes")
        raise BusError(f"{exc}{hint}") from None
    publishers: dict[str, object] = {}
    first = shown = None
    wall0 = time.monotonic()
    with bus, tqdm(total=_total(paths, cfg), unit="msg", desc="replay", disable=not progress,
                   dynamic_ncols=True) as bar:
        try:
            for m in _merged(paths):
                first = m.log_time_ns if first is None else first
                at = (m.log_time_ns - first) / 1e9
                if at < cfg.start:
                    result.skipped["before --start"] += 1
                    continue
                if at > cfg.end:
                    break
                target = _target(m.topic, cfg)
                if isinstance(target, str):
                    result.skipped[target] += 1
                    continue
                key, family = target
                bar.update()
                bar.set_postfix_str(f"{at:.1f} s of archive", refresh=False)
                if live_run and not may_put("replay", key, live_run):  # its router would drop it unseen
                    result.skipped[_refusal(family, live_run)] += 1
                    continue
                if shown is None:
                    shown, wall0 = at, time.monotonic()  # the pace counts from the first message sent
                if cfg.speed > 0:
                    delay = wall0 + (at - shown) / cfg.speed - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                pub = publishers.get(key)
                if pub is None:
                    pub = publishers[key] = bus.publisher(key)  # reliable, blocking: nothing dropped
                pub.put(m.data)
                result.published[family] += 1
                result.archive_s = at - shown
        except ArchiveError as exc:
            raise ArchiveError(f"{exc} (after {sum(result.published.values())} messages were published)") from None
    result.wall_s = time.monotonic() - wall0
    return result
