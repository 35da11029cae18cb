import pytest


@pytest.mark.rattle_sim(preset='clutch_a', parameters={'engine_rpm': 3000.0})
def test_the_idler_gear_rattles_after_a_tip_out(rattle_sim):
    rattle_sim.step(0.5)                                   # wide-open throttle
    assert rattle_sim.latest().effort[0] > 0.0             # the engine drives the clutch
    rattle_sim.publish('throttle', 0.0)                    # tip-out, from the next step on
    rattle_sim.step(1.0)                                   # coast
    unloaded = [abs(m.data[1]) for m in rattle_sim.mesh_accelerations][-500:]
    assert max(unloaded) > 1000.0                          # m/s^2: the unloaded pair rattles
