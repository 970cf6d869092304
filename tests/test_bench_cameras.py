"""What the emulated bench's cameras show (``skingrip emulate --robot``): the placed limb bare
until the operator's ``cream`` on it, so that the reference views a session takes before a
limb's first cream are of the bare limb."""

from __future__ import annotations

import numpy as np

from skingrip_cli.study.study import open_study
from skingrip_cli.usecases.bench import Bench


def test_a_limb_is_bare_until_the_operator_creams_it(calibrated_pilot, tmp_path):
    with open_study(calibrated_pilot) as s:
        bench = Bench(tmp_path / "bench", s, "P01", list(s.protocol.effectors))
        try:
            limbs = list(bench.measured)
            for limb in limbs:
                bench.command(f"place {limb}")
                assert not np.any(bench.scene().cream), limb  # as the participant's limb comes to the bed
            bench.command(f"place {limbs[0]}")
            bench.command("cream")
            creamed = bench.scene()
            assert creamed.cream.sum() > 0 and np.array_equal(creamed.cream, bench.world().cream.cream)
            bench.command(f"place {limbs[1]}")
            assert not np.any(bench.scene().cream)  # the other limb is still bare
            bench.command(f"place {limbs[0]}")
            assert np.array_equal(bench.scene().cream, creamed.cream)  # and the first keeps its cream
        finally:
            bench.stop()
