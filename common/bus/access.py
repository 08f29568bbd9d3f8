"""Who may say what on a run: the bus identities and the one function that builds Zenoh's access control for them.

Every process joins the router as one identity (a Zenoh usrpwd user). The router denies each identity
what is not its part (deny rules over a default of allow, so a key added later is not refused by
accident); what no rule names is allowed:

| identity    | alone may put (under ``lanebus/<run>/``)                   | alone may serve (queryable, reply) | token            |
|-------------|------------------------------------------------------------|------------------------------------|------------------|
| coordinator | control, metrics/launcher/**                               | config, join                       | alive/launcher/** |
| learner     | weights, credit, generation, status, metrics/learner/**     | weights, generation                | alive/learner/**  |
| actor       | rollout/*, fitness/*, metrics/actor/**                     |                                    | alive/actor/**    |
| recorder    | metrics/recorder/**                                        |                                    | alive/recorder/** |
| monitor     | nothing: it subscribes and queries only                    | nothing                            | none              |
| replay      | rollout/*, fitness/*, metrics/** of this run; any other run's keys but control (``lanebus replay``) | nothing | none |

``replay`` (``lanebus replay`` onto a live run) may feed the run's learner archived experience and its
monitor archived metrics, but never speak as its learner: weights, credit, generation and status steer the
live actors and launcher, and a replayed (or forged) one would, until the learner's next (a credit with a
huge limit lets an actor run ahead of the updates). Under another run name (``lanebus replay --run NEW``)
no rule of this run applies. ``replay`` exists only in a local run's per-run credentials (common/bus/credentials.py); the shipped deploy
configs (deploy/zenoh/, made by deploy/launch/zenoh_configs.py) have the other five. The coordinator of a local
run is the router itself, whose own messages no rule applies to. Zenoh applies a rule when the rule's key
expression includes the message's, so a put on a wildcard expression (``lanebus/r/*``) escapes every deny
rule; common/bus/session.py drops such samples at every subscriber.

    acl = access_control({"learner": "lanebus-r-learner", "actor": "lanebus-r-actor"}, run="r")
    conf.insert_json5("access_control", json.dumps(acl))
"""

from __future__ import annotations

import zenoh

from lanebus.common.bus import keys

__all__ = ["DEPLOY_IDENTITIES", "IDENTITIES", "PUTS", "SERVES", "TOKENS", "access_control", "may_put"]

# every identity lanebus knows; DEPLOY_IDENTITIES are the ones the shipped router configs admit
IDENTITIES = ("coordinator", "learner", "actor", "recorder", "monitor", "replay")
DEPLOY_IDENTITIES = ("coordinator", "learner", "actor", "recorder", "monitor")

_RUN = "RUN"  # the keys below are written for this run name, then put under the ACL's prefix


def _suffix(key: str) -> str:
    return key.removeprefix(keys.run_prefix(_RUN) + "/")


# key (under lanebus/<run>/) -> the identities that alone may put or delete on it
PUTS = {
    _suffix(keys.control(_RUN)): ("coordinator",),
    **{_suffix(k): ("learner",) for k in (keys.weights(_RUN), keys.credit(_RUN), keys.generation(_RUN),
                                           keys.status(_RUN))},
    **{_suffix(k): ("actor", "replay") for k in (keys.rollouts(_RUN), keys.all_fitness(_RUN))},
    **{_suffix(keys.role_metrics(_RUN, role)): (identity, "replay")
       for identity, role in (("coordinator", "launcher"), ("learner", "learner"), ("actor", "actor"),
                              ("recorder", "recorder"))},
}
# key -> the identities that alone may declare a queryable on it or reply on it
SERVES = {_suffix(keys.weights(_RUN)): ("learner",), _suffix(keys.generation(_RUN)): ("learner",),
          _suffix(keys.run_config(_RUN)): ("coordinator",), _suffix(keys.join(_RUN)): ("coordinator",)}
# liveliness token keys -> the identities that alone may hold one there
TOKENS = {_suffix(keys.role_alive(_RUN, role)): (identity,)
          for identity, role in (("coordinator", "launcher"), ("learner", "learner"), ("actor", "actor"),
                                 ("recorder", "recorder"))}
# identities that may put nothing (monitor) or hold no token and serve nothing (both)
READ_ONLY = ("monitor",)
NO_TOKEN_NO_QUERYABLE = ("monitor", "replay")

_KINDS = {"put": (PUTS, ["put", "delete"]), "serve": (SERVES, ["declare_queryable", "reply"]),
          "token": (TOKENS, ["liveliness_token"])}


def may_put(identity: str, key: str, run: str) -> bool:
    """Whether a run's router (for ``run``) lets ``identity`` put on the concrete ``key``: what the rules
    :func:`access_control` makes say (a rule applies when its key expression includes the key, as Zenoh
    matches them), for a caller that wants to know before it sends (``lanebus replay``)."""
    target, prefix = zenoh.KeyExpr(key), keys.run_prefix(run)
    for pattern, owners in PUTS.items():
        if zenoh.KeyExpr(f"{prefix}/{pattern}").includes(target):
            return identity in owners
    return identity not in READ_ONLY  # what no rule names, another run's keys included


def access_control(users: dict[str, str], run: str | None = None) -> dict:
    """Zenoh's ``access_control`` section for ``users`` (identity -> usrpwd user name; identities from
    IDENTITIES), for one run or, with ``run`` None, for every run (``lanebus/*/...``: the deploy configs)."""
    unknown = sorted(set(users) - set(IDENTITIES))
    if unknown:
        raise ValueError(f"unknown bus identities {unknown}; valid: {list(IDENTITIES)}")
    prefix = keys.run_prefix(run) if run is not None else f"{keys.ROOT}/*"
    rules, policies = [], []

    def deny(rule_id: str, messages: list[str], key_exprs: list[str], subjects: list[str]) -> None:
        if subjects:
            rules.append({"id": rule_id, "messages": messages, "flows": ["ingress"], "permission": "deny",
                          "key_exprs": key_exprs})
            policies.append({"rules": [rule_id], "subjects": subjects})

    for kind, (table, messages) in _KINDS.items():
        by_owners: dict[tuple[str, ...], list[str]] = {}
        for key, owners in table.items():
            by_owners.setdefault(owners, []).append(f"{prefix}/{key}")
        for owners, exprs in by_owners.items():
            deny(f"{kind}-only-by-{'-'.join(owners)}", messages, exprs, [i for i in users if i not in owners])
    deny("read-only", ["put", "delete"], ["**"], [i for i in users if i in READ_ONLY])
    deny("no-token-no-queryable", ["liveliness_token", "declare_queryable", "reply"], ["**"],
         [i for i in users if i in NO_TOKEN_NO_QUERYABLE])
    return {"enabled": True, "default_permission": "allow", "rules": rules,
            "subjects": [{"id": i, "usernames": [u]} for i, u in users.items()], "policies": policies}
