"""The shaper against the simulated driveline: an abrupt and a ramped tip-out, in lock-step.

The paper's tip-out (Yoon & Kim 2015, Fig. 13): clutch A at 3000 rpm, steady at
wide-open throttle (no impact), then the throttle closes and the driveline coasts
(the unloaded gear rattles, double-sided).  The rattle_sim fixture runs the
simulator paused; the test steps it, and the shaper runs in the fixture's
context, its clock the simulator's ``/clock``.  Each run is recorded; the
integrator's 100 kHz samples in the bag give:

* the engaged pair's peak acceleration in the 0.3 s after the tip-out, where its
  teeth change flanks (the clunk);
* when the unloaded pair's P-P, averaged over 10 firing cycles, comes to stay
  within 25 % of its level in the last second (the rattle settles).

Physics: ramping the torque reversal lowers the impact speed at the flank change
and hardly excites the driveline's 7.6 Hz shuffle, which otherwise modulates the
rattle for seconds.  Measured (tip-out at 0.4-0.6 s, rattle_sim's own
simulation): peak 1710-1842 m/s² abrupt, 835-987 m/s² over a 0.2 s ramp (ratio
0.49-0.54); settling 2.66-2.90 s abrupt, 0.16-0.75 s ramped.  The margins below
keep the direction and most of the size.
"""

import numpy as np
from rclpy.parameter import Parameter
from std_msgs.msg import Float64

from tip_out_shaper.shaper import TipOutShaper

#: Engine speed [rpm], when the throttle closes [s] and how long the run coasts [s].
RPM, TIP_OUT_S, COAST_S = 3000.0, 0.5, 4.0
#: The shaper's ramp [s].
RAMP_S = 0.2
#: Firing period at 3000 rpm (4-cylinder, 4-stroke: 100 Hz) [s].
CYCLE_S = 0.01


def _tip_out(session, ramp_s: float) -> tuple:
    """Run one tip-out; return (engaged peak [m/s²], settling time [s])."""
    from rattle_sim.ros.bag_reader import read_state

    sim = session('clutch_a', parameters={'engine_rpm': RPM}, record=True)
    shaper = TipOutShaper(context=sim.context, parameter_overrides=[
        Parameter('ramp_s', value=ramp_s), Parameter('use_sim_time', value=True)])
    sim.add_node(shaper)
    request = sim.node.create_publisher(Float64, 'throttle_request', 10)
    assert sim.wait_for(lambda: request.get_subscription_count() > 0 and
                        shaper.publisher.get_subscription_count() > 0, 30.0)
    request.publish(Float64(data=1.0))
    assert sim.wait_for(lambda: shaper.throttle == 1.0, 10.0)
    sim.step(TIP_OUT_S)
    request.publish(Float64(data=0.0))
    assert sim.wait_for(lambda: shaper.request == 0.0, 10.0)
    while shaper.throttle is None or shaper.throttle > 0.0:  # 1 ms steps through the ramp
        t = sim.step(0.001)
        assert sim.wait_for(lambda: (shaper.updated_s or 0.0) >= t - 1e-9, 10.0)
    sim.step(TIP_OUT_S + COAST_S - sim.t)
    assert sim.stop() == 0
    rows, columns = read_state(sim.bag)
    t = rows[:, 0]
    engaged = rows[:, columns.index('engaged_mesh.accel')]
    unloaded = rows[:, columns.index('unloaded_mesh.accel')]
    after = (t >= TIP_OUT_S) & (t < TIP_OUT_S + 0.3)
    peak = float(np.abs(engaged[after]).max())
    starts = np.arange(TIP_OUT_S, TIP_OUT_S + COAST_S - CYCLE_S / 2, CYCLE_S)
    pp = np.array([np.ptp(unloaded[(t >= a) & (t < a + CYCLE_S)]) for a in starts])
    mean = np.convolve(pp, np.ones(10) / 10, mode='valid')
    level = mean[-100:].mean()
    near = np.abs(mean / level - 1.0) <= 0.25
    settle = next(i * CYCLE_S for i in range(len(near)) if near[i:].all())
    return peak, settle


def test_a_ramped_tip_out_clunks_less_and_its_rattle_settles_sooner(rattle_sim_session,
                                                                    record_property):
    abrupt_peak, abrupt_settle = _tip_out(rattle_sim_session, 0.0)
    ramped_peak, ramped_settle = _tip_out(rattle_sim_session, RAMP_S)
    print(f'\nengaged peak at the flank change: abrupt {abrupt_peak:.0f} m/s^2, ramped over '
          f'{RAMP_S:g} s {ramped_peak:.0f} m/s^2 (x {ramped_peak / abrupt_peak:.2f}); '
          f'unloaded P-P settles after {abrupt_settle:.2f} s abrupt, {ramped_settle:.2f} s '
          'ramped')
    for name, value in (('abrupt_peak_m_s2', abrupt_peak), ('ramped_peak_m_s2', ramped_peak),
                        ('abrupt_settle_s', abrupt_settle), ('ramped_settle_s', ramped_settle)):
        record_property(name, value)
    assert 1500.0 < abrupt_peak < 2200.0  # the clunk of the paper's clutch A
    assert ramped_peak < 0.65 * abrupt_peak
    assert abrupt_settle > 1.5
    assert ramped_settle < abrupt_settle - 1.0


def test_a_tip_in_passes_at_once_and_a_tip_out_ramps(rattle_sim_session):
    sim = rattle_sim_session('clutch_c')
    shaper = TipOutShaper(context=sim.context, parameter_overrides=[
        Parameter('ramp_s', value=0.01), Parameter('use_sim_time', value=True)])
    sim.add_node(shaper)
    request = sim.node.create_publisher(Float64, 'throttle_request', 10)
    assert sim.wait_for(lambda: request.get_subscription_count() > 0, 30.0)
    for value in (0.2, 0.9):  # the first request, and a tip-in: at once
        request.publish(Float64(data=value))
        assert sim.wait_for(lambda: shaper.throttle == value, 10.0)
    request.publish(Float64(data=0.4))
    assert sim.wait_for(lambda: shaper.request == 0.4, 10.0)
    seen = []
    while shaper.throttle > 0.4:
        t = sim.step(0.001)
        assert sim.wait_for(lambda: (shaper.updated_s or 0.0) >= t - 1e-9, 10.0)
        seen.append(shaper.throttle)
    assert len(seen) >= 10 and seen == sorted(seen, reverse=True)  # down over 10 ms
