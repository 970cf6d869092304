"""``skingrip motors setup``: new tendon motors (XM430-W350-T) set up for the SkinGrip, one at
a time, as its profile names them.

Thin: parse, call one library function (:func:`skingrip_cli.rig.motor_setup.set_up_tendon_motors`),
render.
"""

from __future__ import annotations

import json
from typing import Annotated, Optional

import typer

from skingrip_cli.cli.options import JsonOpt

CONNECT = {
    "left": "Connect ONLY the left tendon motor to the U2D2 (unplug the right one), power it, then press Enter",
    "right": "Now connect ONLY the right tendon motor (unplug the left one), then press Enter",
    "both": "Connect both motors (daisy-chained), then press Enter",
}


def motors_setup(
    port: Annotated[str, typer.Option("--port", help="The U2D2's serial port (a /dev/serial/by-id/... name is steadiest).")],
    effector: Annotated[str, typer.Option("--effector", help="The tool whose profile names the motors.")] = "skingrip",
    profile: Annotated[Optional[str], typer.Option("--profile", help="A profile file or name instead of the effector's.",
                                                   show_default=False)] = None,
    as_json: JsonOpt = False,
):
    """Set up new tendon motors one at a time: find each (every baud rate), give it the profile's
    ID, baud rate, operating mode, current limit and return delay, read them all back, then check
    both together. Refuses two motors on one ID."""
    from skingrip_cli.errors import UsageError
    from skingrip_cli.profiles import load_profile
    from skingrip_cli.rig.motor_setup import set_up_tendon_motors

    prof = load_profile(profile or effector)
    if prof.motors is None:
        raise UsageError(f"the {prof.effector} tool has no tendon motors")
    motors = prof.motors

    def ready(step: str) -> None:
        typer.prompt(CONNECT[step], default="", show_default=False, prompt_suffix=": ", err=as_json)

    done, models = set_up_tendon_motors(port, motors, ready)
    if as_json:
        typer.echo(json.dumps({"port": port, "motors": [
            {"side": s.side, "found": {"id": s.found.motor_id, "baud": s.found.baud, "model_number": s.found.model_number,
                                       "firmware": s.found.firmware},
             "read_back": s.read_back, "changed": list(s.changed)} for s in done], "models": models}))
        return
    for s in done:
        settings = ", ".join(f"{name} {value}" for name, value in s.read_back.items())
        was = f"found as ID {s.found.motor_id} at {s.found.baud:,} baud"
        changed = f"; set {', '.join(s.changed)}" if s.changed else "; nothing to change"
        typer.echo(f"{s.side} motor ({was}{changed}): reads back {settings}")
    typer.echo(f"both motors answer at {motors.baud:,} baud: left ID {motors.ids.left}, right ID {motors.ids.right} "
               f"(model {models['left']}, {models['right']}). Next: skingrip devices set --effector {prof.effector} "
               f"--motor-port {port}, then skingrip doctor")
