"""The suite's topic contract: names, frames, message types and queue depth, in one place.

The simulator (iso_plant_sim), the rig bridge (iso_daq_bridge) and the controller use these
names, so the controller cannot tell the simulator from the rig. Names are relative: start
a node in a namespace (``--ros-args -r __ns:=/rig2``) to run two rigs on one graph.

Plain Python, no ROS import, so the names can be used by tools that do not load rclpy.

Units and signs (SI, REP 103; the rig frame has its origin at the centre of the base joint
circle and z up):
  * ``legs/leg_<i>/force``: geometry_msgs/WrenchStamped, frame_id ``leg_<i>`` (z along the
    leg, from the base joint to the payload joint); axial sensor force in ``force.z``, N,
    positive pushes the payload away from the base; every other field zero.
  * ``base/imu``, ``payload/imu``: sensor_msgs/Imu, frame_id ``base_plate`` (at the rig
    origin) and ``payload_plate`` (at the payload's centre of mass), axes parallel to the
    rig frame at rest. ``linear_acceleration`` is the plate's vibration acceleration in
    m/s^2 without gravity (AC-coupled seismic accelerometers, as on the paper's rig).
    Orientation and angular velocity are not measured: covariance[0] = -1 for both.
  * ``sensor_frame``: iso_interfaces/SensorFrame, all channels of the sample in one
    message (leg forces and the six-axis accelerations of both plates).
  * ``actuator_command``: iso_interfaces/ActuatorCommand, stamped with the stamp of the
    sample it answers.
"""

LEG_COUNT = 6

#: One WrenchStamped per leg; index 0..5 for legs 1..6.
LEG_FORCE_TOPICS = tuple(f'legs/leg_{i}/force' for i in range(1, LEG_COUNT + 1))
LEG_FRAMES = tuple(f'leg_{i}' for i in range(1, LEG_COUNT + 1))

BASE_IMU_TOPIC = 'base/imu'
PAYLOAD_IMU_TOPIC = 'payload/imu'
BASE_FRAME = 'base_plate'
PAYLOAD_FRAME = 'payload_plate'
RIG_FRAME = 'rig'

SENSOR_FRAME_TOPIC = 'sensor_frame'
ACTUATOR_COMMAND_TOPIC = 'actuator_command'
#: Every sample of an in-process loop (iso_rig, iso_sim_rig), in batches published off the
#: loop; the per-sample topics above then carry every N-th sample only.
SENSOR_FRAME_BATCH_TOPIC = 'sensor_frame_batch'
ACTUATOR_COMMAND_BATCH_TOPIC = 'actuator_command_batch'
CONTROLLER_STATUS_TOPIC = 'controller/status'
#: The law in use and its model (iso_interfaces/ControllerDesign), latched, republished on
#: every law change: what tools off the control path compare the loop with.
CONTROLLER_DESIGN_TOPIC = 'controller/design'
#: iso_monitor's per-mode estimates and loop health (MonitorReport) and per-mode
#: transmissibility on a fixed grid (ModalTransmissibility), once a second.
MONITOR_MODES_TOPIC = 'monitor/modes'
MONITOR_TRANSMISSIBILITY_TOPIC = 'monitor/transmissibility'
DIAGNOSTICS_TOPIC = '/diagnostics'
CLOCK_TOPIC = '/clock'
#: What the rig samples (iso_interfaces/RigInfo), announced once by the simulator and the
#: bridge on topics, latched (reliable, transient local, depth 1): rig_info.py.
RIG_INFO_TOPIC = 'rig_info'
#: What a recorder has written (iso_interfaces/RecorderProgress): the lockstep simulators'
#: backpressure (docs/bags.md).
RECORDER_PROGRESS_TOPIC = 'recorder/progress'

#: Queue depth of the per-sample topics (reliable, keep-last). Deep enough for a second's
#: worth of bursts at 1 kHz; lockstep never has more than one sample in flight.
SAMPLE_QUEUE_DEPTH = 1000

#: Message types, as rosbag2 and `ros2 topic` name them.
MESSAGE_TYPES = {
    **{topic: 'geometry_msgs/msg/WrenchStamped' for topic in LEG_FORCE_TOPICS},
    BASE_IMU_TOPIC: 'sensor_msgs/msg/Imu',
    PAYLOAD_IMU_TOPIC: 'sensor_msgs/msg/Imu',
    SENSOR_FRAME_TOPIC: 'iso_interfaces/msg/SensorFrame',
    ACTUATOR_COMMAND_TOPIC: 'iso_interfaces/msg/ActuatorCommand',
    SENSOR_FRAME_BATCH_TOPIC: 'iso_interfaces/msg/SensorFrameBatch',
    ACTUATOR_COMMAND_BATCH_TOPIC: 'iso_interfaces/msg/ActuatorCommandBatch',
    CONTROLLER_STATUS_TOPIC: 'iso_interfaces/msg/ControllerStatus',
    DIAGNOSTICS_TOPIC: 'diagnostic_msgs/msg/DiagnosticArray',
    CLOCK_TOPIC: 'rosgraph_msgs/msg/Clock',
}

#: The topics a rig session consists of (what the recorder takes by default).
SESSION_TOPICS = tuple(MESSAGE_TYPES)

#: What the controller tells tools and what the monitor publishes: not part of a session
#: recording by default (record them with iso_record --topics).
TOOL_MESSAGE_TYPES = {
    CONTROLLER_DESIGN_TOPIC: 'iso_interfaces/msg/ControllerDesign',
    MONITOR_MODES_TOPIC: 'iso_interfaces/msg/MonitorReport',
    MONITOR_TRANSMISSIBILITY_TOPIC: 'iso_interfaces/msg/ModalTransmissibility',
}


def sample_stamp_ns(sample_index: int, sample_rate_hz: float, start_ns: int = 0) -> int:
    """Stamp of sample n in integer nanoseconds: start + round(n * 1e9 / fs).

    Integer arithmetic keeps stamps exact over long runs, so a stamp identifies its sample.
    """
    return int(start_ns) + int(round(int(sample_index) * 1e9 / float(sample_rate_hz)))


def stamp_to_ns(stamp) -> int:
    """A builtin_interfaces/Time (anything with sec and nanosec) as integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def set_stamp(stamp, ns: int) -> None:
    """Write integer nanoseconds into a builtin_interfaces/Time in place."""
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)
