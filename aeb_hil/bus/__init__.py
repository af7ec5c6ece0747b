"""The bus and time layer both nodes stand on (below the plant and the ECU, above the contract).

- :mod:`~aeb_hil.bus.clock`: integer time (ns, plant steps) and the monotonic clock;
- :mod:`~aeb_hil.bus.schedule`: what is due at a step (frames by their DBC period, ticks);
- :mod:`~aeb_hil.bus.engine`: the one stepped loop (inprocess, lockstep) and realtime pacing;
- :mod:`~aeb_hil.bus.lockstep`: ``HIL_Tick``/``HIL_TickDone``, master and node ends;
- :mod:`~aeb_hil.bus.receiver`: per-node receive state: E2E, SecOC, staleness;
- :mod:`~aeb_hil.bus.config`: which bus to open from python-can's arguments;
- :mod:`~aeb_hil.bus.broker`, :mod:`~aeb_hil.bus.inproc`: the default transports;
- :mod:`~aeb_hil.bus.errors`: the one-line ``error:`` of every command.
"""
