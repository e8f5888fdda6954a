"""Who may say what on a fleet's zenoh network with onboard execution: the router's access
control (zenoh's ACL, https://zenoh.io/docs/manual/access-control).

`fleet_access_control(fleet, size)` is the `access_control` section of the router's config
(`swarm-gcs router --acl FLEET.toml`): every session is identified by its user name (zenoh's
user/password authentication, so the router needs its dictionary of users), and by default
nothing is allowed. User ``drone<i>`` may put only drone i's keys (its report, its plan, its
ADMM messages as sender i) and hold only its agent's liveliness token; user ``station`` may
put only the mission order and goal changes and hold the station's token. Every user may
subscribe to the fleet's keys and receive them. A put on another's key, or by a session with
no valid user (an intruder, refused at the handshake), goes nowhere; a companion's report
that names another drone than its key does is dropped and counted by its receivers
(`gcs.onboard.messages.report_on`).

Peers that connect to each other directly bypass the router: with access control every
session is a zenoh client of the router (`mode: "client"`).
"""

from __future__ import annotations

from typing import Any

from planner.protocol.zenoh_transport import fleet_key

STATION_USER = "station"


def drone_user(drone: int) -> str:
    """The zenoh user name of drone `drone`'s companion."""
    return f"drone{drone}"


def fleet_access_control(fleet: str, size: int) -> dict[str, Any]:
    """The router's `access_control` for fleet `fleet` of `size` drones."""
    everything = fleet_key(fleet, "**")
    rules: list[dict[str, Any]] = [
        {"id": "listen", "permission": "allow", "flows": ["ingress"],
         "messages": ["declare_subscriber", "declare_liveliness_subscriber",
                      "liveliness_query"],
         "key_exprs": [everything]},
        {"id": "hear", "permission": "allow", "flows": ["egress"],
         "messages": ["put", "delete", "declare_subscriber", "liveliness_token",
                      "declare_liveliness_subscriber", "liveliness_query", "reply"],
         "key_exprs": [everything]},
        {"id": "station", "permission": "allow", "flows": ["ingress"],
         "messages": ["put", "liveliness_token"],
         "key_exprs": [fleet_key(fleet, "onboard", "mission"), fleet_key(fleet, "goal", "*"),
                       fleet_key(fleet, "alive", "station")]},
    ]
    subjects = [{"id": STATION_USER, "usernames": [STATION_USER]}]
    policies = [{"rules": ["listen", "hear", "station"], "subjects": [STATION_USER]}]
    for i in range(size):
        user = drone_user(i)
        rules.append({
            "id": user, "permission": "allow", "flows": ["ingress"],
            "messages": ["put", "liveliness_token"],
            "key_exprs": [fleet_key(fleet, "onboard", "state", i), fleet_key(fleet, "plan", i),
                          fleet_key(fleet, "admm", i, "**"), fleet_key(fleet, "alive", "agent", i)],
        })
        subjects.append({"id": user, "usernames": [user]})
        policies.append({"rules": ["listen", "hear", user], "subjects": [user]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}
