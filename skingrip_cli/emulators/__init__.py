"""Emulators of third-party robot hardware, for the real drivers to talk to.

Wire-level, each on a pseudo-terminal over :class:`~skingrip_cli.emulators.pty.PtyDevice`: the
capacitance board (:mod:`~skingrip_cli.emulators.capboard`), the Dynamixel Protocol 2.0 bus
(:mod:`~skingrip_cli.emulators.dynamixel`) and the Stretch RE1's USB boards
(:mod:`~skingrip_cli.emulators.stretch`). In process: a stand-in for stretch_body's ``Robot``
(:mod:`~skingrip_cli.emulators.stretch_standin`). :mod:`~skingrip_cli.usecases.bench` serves a
whole bench of them.
"""
