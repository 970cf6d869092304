"""Building the simulated body for a participant's trial or calibration, seeded from the study."""

from __future__ import annotations

import numpy as np

from skingrip_cli import effectors
from skingrip_cli.sim.world import SimSettings, World


def sim_seed(study_seed: int, *key: int) -> int:
    return int(np.random.SeedSequence(study_seed, spawn_key=(3, *key)).generate_state(1)[0])


def participant_index(study, pid: str) -> int:
    return study.protocol.participants.ids().index(pid) + 1


def build_world(study, profile, pid: str, limb: str, measurement, key: tuple[int, ...], settings: SimSettings | None = None) -> World:
    """The world of ``pid``'s ``limb`` for ``profile``'s tool. The electrodes' own constants come
    from (study seed, participant, effector) so calibration and trials see the same sensor."""
    p = study.protocol
    world = World(
        profile,
        measurement.length_cm,
        measurement.diameters_cm,
        p.cream.sections,
        p.measurements.sections,
        seed=sim_seed(study.seed, participant_index(study, pid), *key),
        settings=settings,
    )
    # the tool's electrodes are the same physical sensor in every session of this participant
    from skingrip_cli.sim.capacitance import CapacitanceModel

    tool = effectors.get(profile.effector)
    sensor_rng = np.random.default_rng(sim_seed(study.seed, participant_index(study, pid), tool.sensor_key))
    model = CapacitanceModel(profile.n_electrodes, sensor_rng, small=tool.small_electrodes)
    model.rng = world.rng
    world.cap = model
    return world


def tool_margin(profile) -> float:
    """Half the tool's length along the limb: how far inside each end of the limb it travels."""
    return effectors.get(profile.effector).margin_m
