"""The node's inputs, taken from their queues by the integration loop, not by the executor.

An rclpy subscription served by an executor costs a Python callback per message
(tens of µs of executor bookkeeping each, on the main thread, competing with the
integration thread for the interpreter lock): a controller publishing at 10 kHz
took half a core.  A :class:`TakenInput` is a subscription that no executor waits
on: the integration loop takes whatever is queued at each chunk boundary, as
serialized CDR bytes (about 4 µs each, measured), with the message info that
holds the publisher's sequence number.  The bytes are what a bag records, so
nothing is serialized again.

The DDS reader is the same as a callback subscription's (same topic, type and
QoS, visible in the ROS graph under the node); only rclpy's wrapper differs, so
this module uses rclpy's C extension (``rclpy.impl.implementation_singleton``),
the one that :meth:`rclpy.node.Node.create_subscription` itself calls.
"""

from typing import Optional, Tuple

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.type_support import check_is_valid_msg_type

__all__ = ['TakenInput']


class TakenInput:
    """A subscription whose messages are taken by the caller, as CDR bytes.

    :param node: the rclpy node that owns it
    :param topic: the topic name, as the node would create it (relative names resolve
        in the node's namespace, remappings apply)
    :param msg_type: the message class
    :param qos: the rclpy QoS profile
    """

    def __init__(self, node, topic: str, msg_type, qos) -> None:
        self.topic = topic
        self.msg_type = msg_type
        check_is_valid_msg_type(msg_type)  # and load its type support
        with node.handle:
            self._handle = _rclpy.Subscription(node.handle, msg_type, topic,
                                               qos.get_c_qos_profile())

    def take_one(self) -> Optional[Tuple[bytes, dict]]:
        """Return the oldest queued message as ``(cdr bytes, message info)``, or None.

        The info holds ``publication_sequence_number`` (the publisher's count).
        """
        return self._handle.take_message(self.msg_type, True)

    def destroy(self) -> None:
        """Destroy the subscription (before its node)."""
        self._handle.destroy_when_not_in_use()
