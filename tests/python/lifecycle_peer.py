#!/usr/bin/env python3
"""Drives a Phantom node's lifecycle from rclpy, as `ros2 lifecycle` and Nav2's lifecycle
manager do: the `lifecycle_msgs` services (GetState, GetAvailableStates,
GetAvailableTransitions, ChangeState) and `~/transition_event`.

argv: OUT_JSON NODE [ARGS...]. Starts `lib/phantom/NODE` from the installed prefix
(AMENT_PREFIX_PATH) with ARGS, then: reads its state; deactivates it and counts what it
publishes while inactive; asks for a transition that does not leave the state (refused);
activates it again; deactivates, cleans it up, configures it and shuts it down; stops it with
SIGINT. With `-p autostart:=false` in ARGS it first configures and activates a node that
started unconfigured. Writes what it saw to OUT_JSON; the Rust test judges it.

Output watched per node: `/cmd_vel` (a driving node), `/dlio/odom_node/odom` (the twin).
"""
import json
import pathlib
import signal
import subprocess
import sys
import time

import rclpy

import ros_service
from ament_index_python.packages import get_package_prefix
from geometry_msgs.msg import Twist
from lifecycle_msgs.msg import Transition, TransitionEvent
from lifecycle_msgs.srv import ChangeState, GetAvailableStates, GetAvailableTransitions, GetState
from nav_msgs.msg import Odometry
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data


def call(node, srv_type, name, request, timeout=20.0):
    """A service call with 20 s to answer and 60 s for the service to appear."""
    return ros_service.call(node, srv_type, name, request, timeout=timeout, wait=60.0)


def spin_for(node, seconds):
    end = time.time() + seconds
    while time.time() < end:
        rclpy.spin_once(node, timeout_sec=0.02)


def main():
    out, name, extra = pathlib.Path(sys.argv[1]), sys.argv[2], sys.argv[3:]
    exe = pathlib.Path(get_package_prefix('phantom')) / 'lib' / 'phantom' / name
    stderr = out.with_suffix('.stderr')
    workdir = out.parent / 'work'
    workdir.mkdir(exist_ok=True)
    args = [str(exe)] + (['--ros-args'] + extra if extra else [])
    proc = subprocess.Popen(args, cwd=workdir, stderr=open(stderr, 'w'), stdout=subprocess.DEVNULL)
    rclpy.init(args=[])  # ARGS are the node's, not this peer's
    node = rclpy.create_node('lifecycle_peer')
    base = f'/{name}'
    rel = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    outputs, events = [], []
    node.create_subscription(Twist, '/cmd_vel', lambda m: outputs.append(time.time()), rel)
    if name == 'twin':
        node.create_subscription(Odometry, '/dlio/odom_node/odom',
                                 lambda m: outputs.append(time.time()), qos_profile_sensor_data)
    node.create_subscription(TransitionEvent, f'{base}/transition_event', lambda m: events.append(
        [m.transition.id, m.transition.label, m.start_state.id, m.goal_state.id]), rel)
    result = {'node': name, 'steps': []}

    def state():
        s = call(node, GetState, f'{base}/get_state', GetState.Request()).current_state
        return [s.id, s.label]

    def change(label, tid=0):
        t = Transition(id=tid, label=label)
        ok = call(node, ChangeState, f'{base}/change_state', ChangeState.Request(transition=t)).success
        result['steps'].append({'request': label or tid, 'success': ok, 'state': state()})
        return ok

    def outputs_in(seconds):
        spin_for(node, 0.5)  # the zero commands of a deactivation, in flight
        start = len(outputs)
        spin_for(node, seconds)
        return len(outputs) - start

    try:
        result['initial'] = state()
        if result['initial'][1] == 'unconfigured':
            result['unconfigured_outputs'] = outputs_in(1.5)
            change('configure')
            change('activate')
        result['states'] = [[s.id, s.label] for s in call(
            node, GetAvailableStates, f'{base}/get_available_states',
            GetAvailableStates.Request()).available_states]
        result['available'] = [t.transition.label for t in call(
            node, GetAvailableTransitions, f'{base}/get_available_transitions',
            GetAvailableTransitions.Request()).available_transitions]
        result['active_outputs'] = outputs_in(1.5)
        change('', Transition.TRANSITION_DEACTIVATE)
        result['inactive_outputs'] = outputs_in(1.5)
        change('deactivate')  # not from inactive: refused
        change('activate')
        result['reactivated_outputs'] = outputs_in(1.5)
        change('deactivate')
        change('cleanup')
        change('configure')
        change('shutdown')
        result['finalized_outputs'] = outputs_in(1.0)
        spin_for(node, 0.5)
        result['events'] = events
    except RuntimeError as e:
        result['error'] = str(e)
    proc.send_signal(signal.SIGINT)
    try:
        result['exit_code'] = proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        result['exit_code'] = 'timeout'
    result['stderr'] = stderr.read_text()
    out.write_text(json.dumps(result))
    node.destroy_node()
    rclpy.shutdown()


if __name__ == '__main__':
    main()
