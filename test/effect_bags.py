"""
Bags whose inputs reached the recorder in another sample interval than they took effect in.

Made from a fixture of test/data without ROS, with the node's ``force_status`` recorded or
not: offline and live regression must place each input where the status shows it took
effect.
"""

from tcp_muscle_control.bag.storage import BagReader, BagWriter, typestore
from tcp_muscle_control.bag.topics import force_topic


def status_array(finger, values):
    """Return a ``force_status`` DiagnosticArray of one finger's ``{key: text}``."""
    types = typestore().types
    status = types['diagnostic_msgs/msg/DiagnosticStatus'](
        level=0, name=finger, message=values['mode'], hardware_id=f'{finger}_muscle',
        values=[types['diagnostic_msgs/msg/KeyValue'](key=k, value=v)
                for k, v in values.items()])
    header = types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=0, nanosec=0), frame_id='')
    return types['diagnostic_msgs/msg/DiagnosticArray'](header=header, status=[status])


def setpoint_received_off(src, dst, shift, statuses):
    """
    Rewrite ``src`` with its first setpoint reaching the recorder ``shift`` samples off.

    Positive: after the sample ``shift`` samples past the one that answered it (a latched
    setpoint whose first delivery to the recorder was lost and repaired); negative: before
    a sample it did not yet take effect at (the node's executor ran behind its loop).
    With ``statuses``, the node's ``force_status`` is recorded as the node publishes it:
    after every sample, and right when it applied each setpoint, carrying the stamp of the
    last sample it had handled (where it was applied in ``src``).
    """
    topic = '/hand/index/force_setpoint'
    with BagReader(src) as bag, BagWriter(dst) as writer:
        items = list(bag.messages())
        for name, info in bag.topics.items():
            writer.add_topic(name, info.msgtype, info.offered_qos)
        samples = [i for i, m in enumerate(items) if m.topic == force_topic('index')]
        first = next(i for i, m in enumerate(items) if m.topic == topic)
        answer = next(k for k, i in enumerate(samples) if i > first)
        moved = items[samples[answer + shift]].timestamp_ns + 50_000_000 if shift > 0 else \
            items[samples[answer + shift]].timestamp_ns - 50_000_000
        state = {'mode': 'idle', 'target_n': 'none', 'source': 'none',
                 'target_stamp': 'none', 'stamp': 'none'}
        for i, m in enumerate(items):
            writer.write(m.topic, moved if i == first else m.timestamp_ns, m.data)
            if not statuses or m.topic not in (topic, force_topic('index')):
                continue
            msg = m.decode()
            if m.topic == topic:
                state.update(mode='tracking', target_n=f'{msg.data:.6f}', source='setpoint',
                             target_stamp=f'{m.timestamp_ns * 1e-9:.9f}')
            else:
                stamp = msg.header.stamp
                state['stamp'] = f'{stamp.sec}.{stamp.nanosec:09d}'
            writer.write_message('/hand/force_status', m.timestamp_ns + 1_000_000,
                                 status_array('index', dict(state)),
                                 'diagnostic_msgs/msg/DiagnosticArray')
