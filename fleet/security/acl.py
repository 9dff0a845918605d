"""The router's access-control config: which member may do what on which key (least privilege).

Pure: a team and a fleet name in, a JSON-ready dict out. Each member (a certificate common
name, :func:`members`) gets a list of :class:`Grant` (:func:`grants`); :func:`router_config`
turns them into Zenoh 1.x ``access_control`` rules, subjects (by ``cert_common_names``) and
policies under ``default_permission: "deny"``, beside the router's TLS settings.

The details are in docs/security.md, "`fleet/security/acl.py`".
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal, NamedTuple

from fleet.config.schema import Team
from fleet.security.names import (
    BRIDGE,
    OPERATOR,
    RECORDER,
    ROUTER,
    SIM,
    agent,
    guard,
)
from fleet.wire import keys
from fleet.wire.ros2 import cmd_vel_key

Action = Literal["put", "subscribe", "token", "watch", "serve", "asked", "query"]
Flow = Literal["ingress", "egress"]

# The Zenoh messages each action allows, per flow (see the module docstring).
MESSAGES: dict[Action, dict[Flow, tuple[str, ...]]] = {
    "put": {"ingress": ("put",)},
    "subscribe": {"ingress": ("declare_subscriber",), "egress": ("put",)},
    "token": {"ingress": ("liveliness_token",)},
    "watch": {
        "ingress": ("declare_liveliness_subscriber", "liveliness_query"),
        "egress": ("liveliness_token",),
    },
    "serve": {"ingress": ("declare_queryable", "reply")},
    "asked": {"egress": ("query",)},
    "query": {"ingress": ("query",), "egress": ("reply",)},
}
# What a member that puts (queries) learns of the others: where they listen (answer).
_LEARN: dict[Action, str] = {"put": "declare_subscriber", "query": "declare_queryable"}


class Grant(NamedTuple):
    """One thing a member may do: ``action`` on the key expression ``key``."""

    action: Action
    key: str


def ros2_key(team: Team, robot: str) -> str | None:
    """The ROS 2 cmd_vel key robot ``robot``'s guard puts, or None when it has no namespace."""
    namespace = team.robot(robot).namespace
    if namespace is None:
        return None
    ros2 = team.ros2
    return cmd_vel_key(namespace, stamped=ros2.stamped, key_format=ros2.keys, domain=ros2.domain)


def grants(team: Team, fleet: str, robots: Sequence[str] | None = None) -> dict[str, list[Grant]]:
    """Each member's grants (common name -> grants), for ``robots`` of ``team`` (default: all).

    The router has none: it opens no client session, and its own in-process publishers and
    subscribers are not filtered."""
    ids = team.ids if robots is None else tuple(robots)
    out: dict[str, list[Grant]] = {
        ROUTER: [],
        BRIDGE: [
            Grant("put", keys.frame(fleet)),
            Grant("subscribe", keys.truth(fleet)),
            Grant("subscribe", keys.all_guards(fleet)),
            Grant("watch", keys.all_alive(fleet)),
            Grant("watch", keys.all_guards(fleet)),
            Grant("query", keys.all_guards(fleet)),  # the guards' states, once at start
        ],
        SIM: [
            Grant("put", keys.truth(fleet)),
            Grant("subscribe", keys.all_bases(fleet)),
            Grant("watch", keys.all_alive(fleet)),
        ],
        RECORDER: [
            Grant("subscribe", keys.everything(fleet)),
            Grant("watch", keys.everything(fleet)),
            Grant("token", keys.recorder_alive(fleet)),
        ],
        OPERATOR: [  # fleet stop / go; fleet status (reads, never holds a token)
            Grant("put", keys.estop(fleet)),
            Grant("query", keys.all_guards(fleet)),
            Grant("query", keys.latch(fleet)),  # what the latch holds for the unreachable
            Grant("subscribe", keys.latch(fleet)),
            Grant("watch", keys.all_guards(fleet)),
            Grant("watch", keys.all_alive(fleet)),
            Grant("watch", keys.recorder_alive(fleet)),
            Grant("subscribe", keys.frame(fleet)),
            Grant("subscribe", keys.truth(fleet)),
            Grant("subscribe", keys.all_cmds(fleet)),
            Grant("subscribe", keys.all_telemetry(fleet)),
            Grant("subscribe", keys.all_guards(fleet)),
        ],
    }
    for r in ids:
        out[agent(r)] = [
            Grant("put", keys.cmd(fleet, r)),
            Grant("put", keys.telemetry(fleet, r)),
            Grant("token", keys.alive(fleet, r)),
            Grant("subscribe", keys.frame(fleet)),
            Grant("subscribe", keys.guard(fleet, r)),
            Grant("query", keys.guard(fleet, r)),  # its guard's state, once at start
        ]
        ros2 = ros2_key(team, r)
        out[guard(r)] = [
            Grant("put", keys.base(fleet, r)),
            *([Grant("put", ros2)] if ros2 is not None else []),
            Grant("put", keys.guard(fleet, r)),
            Grant("token", keys.guard(fleet, r)),
            Grant("serve", keys.guard(fleet, r)),
            Grant("asked", keys.all_guards(fleet)),
            Grant("subscribe", keys.cmd(fleet, r)),
            Grant("subscribe", keys.estop(fleet)),
            Grant("subscribe", keys.latch(fleet)),  # the latch holder's heartbeat: the deadman
            Grant("subscribe", keys.frame(fleet)),  # seq and stamp: the bound on commands
            Grant("watch", keys.alive(fleet, r)),
        ]
    return out


def access_control(team: Team, fleet: str, robots: Sequence[str] | None = None) -> dict[str, Any]:
    """Zenoh's ``access_control`` section: one subject, one policy and a few rules per member,
    everything else denied."""
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for cn, granted in grants(team, fleet, robots).items():
        ids: list[str] = []
        for action in MESSAGES:
            keys_of = [g.key for g in granted if g.action == action]
            if not keys_of:
                continue
            for flow, messages in MESSAGES[action].items():
                rule_id = f"{cn} {action} {flow}"
                rules.append(_rule(rule_id, flow, messages, keys_of))
                ids.append(rule_id)
            if action in _LEARN:
                rule_id = f"{cn} {action} learns"
                outside = [k for k in keys_of if not k.startswith(keys.prefix(fleet) + "/")]
                learn = [keys.everything(fleet), *outside]  # outside: a guard's ROS 2 key
                rules.append(_rule(rule_id, "egress", (_LEARN[action],), learn))
                ids.append(rule_id)
        if not ids:
            continue
        subjects.append({"id": cn, "cert_common_names": [cn]})
        policies.append({"id": cn, "rules": ids, "subjects": [cn]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def _rule(rule_id: str, flow: str, messages: Sequence[str], key_exprs: list[str]) -> dict[str, Any]:
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": [flow],
        "messages": list(messages),
        "key_exprs": key_exprs,
    }


class TlsFiles(NamedTuple):
    """The router's TLS files (absolute paths, as written in its config)."""

    ca: str
    certificate: str
    private_key: str


def router_config(
    team: Team, fleet: str, listen: str, tls: TlsFiles, robots: Sequence[str] | None = None
) -> dict[str, Any]:
    """The secured router's whole Zenoh config: router mode, one ``tls/`` listen endpoint, mutual
    TLS with the fleet's CA, and :func:`access_control`."""
    return {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "transport": {
            "link": {
                "tls": {
                    "root_ca_certificate": tls.ca,
                    "listen_certificate": tls.certificate,
                    "listen_private_key": tls.private_key,
                    "enable_mtls": True,
                }
            }
        },
        "access_control": access_control(team, fleet, robots),
    }
