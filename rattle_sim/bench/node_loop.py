"""The node's integration loop, piece by piece: the CPU of each step of a chunk.

The node bench measures CPU per thread of a running ``sim_node``; this measures where
the integration thread's share goes.  It builds the node in this process (its own ROS
domain, nothing paced) and runs the loop's steps by hand, chunk after chunk, timing
each with the thread's CPU clock: the chunk's stamps, the inputs taken, the engine's
advance, the pacer's record, the diagnostics window, and the publishing (the messages
of every stamp filled from their templates and sent; with recording, handed to the
bag too).  Without sleeping between chunks, so these are the costs with warm caches:
a paced node, which sleeps between chunks, pays more for the same work.
"""

import os
import tempfile
import time

__all__ = ['loop_pieces', 'PIECES']

#: The steps of a chunk, in the order the loop runs them.
PIECES = ('stamps', 'inputs', 'advance', 'pacer', 'window', 'publish')

#: Chunks timed per configuration, after as many untimed.
CHUNKS = 1500


def loop_pieces(*, preset: str = 'clutch_a', rpm: float = 1800.0,
                loop_periods_s=(0.001, 0.004), chunks: int = CHUNKS) -> dict:
    """Return ``{label: {piece: µs per chunk, 'total': …, 'per_simulated_s': CPU s}}``.

    One configuration per loop period at real time, without and with recording (the
    analysis profile), each from a node of its own.

    :param preset: the driveline preset
    :param rpm: engine speed [rev/min]
    :param loop_periods_s: the node's ``loop_period_s`` values to measure [s]
    :param chunks: chunks timed per configuration
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from rattle_sim.ros.node import SimNode

    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for period in loop_periods_s:
            for recording in (False, True):
                context = Context()
                rclpy.init(args=['--ros-args', '--log-level', 'warn'], context=context,
                           domain_id=200 + os.getpid() % 30)
                params = {'preset': preset, 'engine_rpm': float(rpm),
                          'loop_period_s': float(period), 'duration_s': 1e-3}
                if recording:
                    params['record_path'] = os.path.join(tmp, f'bag_{period}')
                node = SimNode(context=context, parameter_overrides=[
                    Parameter(name, value=value) for name, value in params.items()])
                try:
                    node.runner.join(30.0)  # the loop ran its 1 ms and stopped
                    label = f'{period * 1e3:g} ms loop' + (', recording' if recording else '')
                    results[label] = _time_chunks(node, chunks)
                finally:
                    node.finish()
                    node.destroy_node()
                    rclpy.try_shutdown(context=context)
    return results


def _time_chunks(node, chunks: int) -> dict:
    """Run ``2 chunks`` chunks of the node's loop by hand; time the second half per piece."""
    runner, sim = node.runner, node.sim
    runner.duration_s = 0.0
    spent = dict.fromkeys(PIECES, 0.0)
    simulated, clock = 0.0, time.thread_time
    for k in range(2 * chunks):
        c0 = clock()
        stamps, samples = runner._next_stamps(1.0)
        c1 = clock()
        runner.take_inputs()
        c2 = clock()
        t0 = sim.t
        rows = sim.advance(stamps[-1], out=runner._rows_buffer(stamps[-1]))
        c3 = clock()
        runner.pacer.record(stamps[-1])
        c4 = clock()
        runner.window.add(rows)
        c5 = clock()
        runner.on_chunk(rows, stamps, runner._sample_index(rows, samples))
        c6 = clock()
        if k >= chunks:
            simulated += sim.t - t0
            for piece, cost in zip(PIECES, (c1 - c0, c2 - c1, c3 - c2, c4 - c3, c5 - c4,
                                            c6 - c5)):
                spent[piece] += cost
    figures = {piece: 1e6 * cost / chunks for piece, cost in spent.items()}
    figures['total'] = sum(figures[p] for p in PIECES)
    figures['per_simulated_s'] = sum(spent.values()) / simulated
    figures['periods_per_chunk'] = round(simulated / chunks / node.pacer.period_s)
    return figures
