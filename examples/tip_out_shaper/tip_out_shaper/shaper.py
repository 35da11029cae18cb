"""``tip_out_shaper``: passes throttle requests on, but ramps a tip-out instead of stepping it.

It subscribes to ``throttle_request`` (``std_msgs/msg/Float64``, 0..1) and publishes
``throttle`` for the driveline (rattle_sim's input).  A request above the current
throttle (a tip-in) passes at once; a request below it (a tip-out) is ramped down
linearly over ``ramp_s`` seconds of the node's clock, updated ``update_rate_hz``
times a second.  With ``use_sim_time`` the clock is the simulator's ``/clock``.
"""

import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import Float64

__all__ = ['main', 'TipOutShaper']


class TipOutShaper(Node):
    """The shaper node (parameters ``ramp_s`` [s] and ``update_rate_hz`` [Hz])."""

    def __init__(self, **kwargs) -> None:
        super().__init__('tip_out_shaper', **kwargs)
        self.ramp_s = float(self.declare_parameter('ramp_s', 0.2).value)
        rate = float(self.declare_parameter('update_rate_hz', 1000.0).value)
        self.publisher = self.create_publisher(Float64, 'throttle', 100)
        self.create_subscription(Float64, 'throttle_request', self._on_request, 100)
        self.create_timer(1.0 / rate, self._update)
        #: The throttle last published (None before the first request).
        self.throttle = None
        #: The last request received (None before the first).
        self.request = None
        #: The clock time of the last update [s], or None.
        self.updated_s = None
        self._ramp = None  # (start [s], from, to)

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_request(self, msg: Float64) -> None:
        target = min(max(float(msg.data), 0.0), 1.0)
        self.request = target
        if self.throttle is not None and target < self.throttle and self.ramp_s > 0.0:
            self._ramp = (self._now_s(), self.throttle, target)
        else:
            self._ramp = None
            self._publish(target)

    def _update(self) -> None:
        now = self._now_s()
        if self._ramp is not None:
            start, begin, end = self._ramp
            progress = (now - start) / self.ramp_s
            if progress >= 1.0:
                self._ramp = None
                self._publish(end)
            else:
                self._publish(begin + (end - begin) * max(progress, 0.0))
        self.updated_s = now

    def _publish(self, throttle: float) -> None:
        self.throttle = throttle
        self.publisher.publish(Float64(data=throttle))


def main(args=None) -> int:
    """Run the shaper until Ctrl-C."""
    rclpy.init(args=args)
    node = TipOutShaper()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
