"""Observers (``lanebus monitor``, the Foxglove bridge) can never hold up a run.

A run's messages are reliable and their publishers block rather than drop (``common/bus/session.py``): nothing a
learner or a recorder must see is lost. A Zenoh router forwards a blocking put to every matching
subscriber, so one subscriber that stops reading (a monitor whose terminal is paused or whose laptop
sleeps, a bridge on a slow link) filled its link's queue and then stopped every publisher: measured, a
CartPole run went from 2500 env steps/s to 0 a few seconds after a subscriber to ``lanebus/<run>/**`` was
SIGSTOPped, and Ctrl-C took 132 s to end it.

An observer's session therefore takes one of :data:`OBSERVER_ZIDS` as its Zenoh id, and every router lanebus
configures (the launcher's, ``lanebus router``, the files in deploy/zenoh/) overwrites the congestion control
of what it sends those ids to *drop* (:func:`observer_qos`, Zenoh's ``qos/network`` rules by zid): a slow
observer loses its own copies, and only those. A Zenoh id must be unique on a router, so an observer takes
the first id no other session holds; at most ``len(OBSERVER_ZIDS)`` observers watch one router at a time.
A session that claims an observer id only makes its own delivery lossy.

    >>> observer_qos()[0]["overwrite"]
    {'congestion_control': 'drop'}
"""

from __future__ import annotations

__all__ = ["OBSERVER_ZIDS", "observer_qos"]

# 16-byte Zenoh ids, written as Zenoh writes them (hex, no leading zero): "0b5e7ve" is not hex, "b5e7" is
OBSERVER_ZIDS = tuple(f"b5e7{i:028x}" for i in range(1, 9))


def observer_qos() -> list[dict]:
    """A router's ``qos/network`` rules: puts it sends to an observer's zid are dropped when that link is full."""
    return [{"id": "lanebus-observers", "zids": list(OBSERVER_ZIDS), "messages": ["put"], "flows": ["egress"],
             "overwrite": {"congestion_control": "drop"}}]
