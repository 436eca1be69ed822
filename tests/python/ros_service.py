"""One ROS 2 service call from a test peer, with its deadlines: the peers' shared helper."""
import time

import rclpy


def call(node, srv_type, name, request, timeout=10.0, wait=30.0):
    """`request` to the service `name` of type `srv_type`: its response, or RuntimeError when
    the service does not appear within `wait` s or does not answer within `timeout` s."""
    client = node.create_client(srv_type, name)
    if not client.wait_for_service(timeout_sec=wait):
        raise RuntimeError(f'no service {name}')
    future = client.call_async(request)
    deadline = time.time() + timeout
    while not future.done() and time.time() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    if not future.done():
        raise RuntimeError(f'{name}: no answer')
    return future.result()
