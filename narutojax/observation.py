"""The simulator protocol and its host calls, now in ``narutojax.sim.simulator`` (re-exported here
for code that imports them from this module)."""

from narutojax.sim.simulator import (  # noqa: F401
    HostSimulator,
    RecordedSimulator,
    Simulator,
    gt_move_free,
    host_simulator,
    noise_seed,
    observe_frame,
    scene_simulator,
    stratified_pixels,
)
