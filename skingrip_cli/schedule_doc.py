"""The schedule as a stable JSON document (``protocol schedule --json``; see docs/data.md, "JSON output")."""

from __future__ import annotations

from skingrip_cli.protocol import LoadedProtocol
from skingrip_cli.randomization import check_seed, plan_schedule


def schedule_document(loaded: LoadedProtocol, seed: int | None) -> dict:
    p = loaded.protocol
    if seed is None:
        seed = p.randomization.seed if p.randomization.seed is not None else 0
    slots = plan_schedule(p, check_seed(seed))
    participants = []
    for pid in p.participants.ids():
        mine = [s for s in slots if s.participant == pid]
        order = []
        for s in mine:
            if s.effector not in order:
                order.append(s.effector)
        participants.append(
            {
                "id": pid,
                "effector_order": order,
                "slots": [{k: v for k, v in s.as_dict().items() if k != "participant"} for s in mine],
            }
        )
    return {
        "protocol": p.name,
        "protocol_sha256": loaded.sha256,
        "seed": seed,
        "randomization": p.randomization.model_dump(exclude={"seed"}),
        "participants": participants,
    }
