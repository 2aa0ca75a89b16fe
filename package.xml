<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tcp_muscle_control</name>
  <version>0.1.0</version>
  <description>
    Force control of twisted-and-coiled polymer (TCP) artificial muscles in the five fingers of
    the HBS 2.0 humanoid hand: HX711 load-cell driver over spidev or GPIO lines (libgpiod),
    TLV5628 DAC (spidev) and PCA9685 PWM (I2C) muscle drivers, open-loop, P, feedforward-P, PI
    and Takagi-Sugeno-Kang fuzzy force controllers, a muscle simulator behind chip emulators,
    bag record/replay/regression tools and a TSK tuner.
  </description>
  <maintainer email="maintainers@tcp-muscle-control.invalid">tcp_muscle_control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <!-- The hand's action servers (GripperCommand, ParallelGripperCommand,
       FollowJointTrajectory): the distribution's package; the pip path builds the same
       definitions from interfaces/ (doc/development.md). -->
  <depend>control_msgs</depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-spidev</exec_depend>
  <exec_depend>python3-smbus2-pip</exec_depend>
  <exec_depend>python3-gpiod-pip</exec_depend>
  <exec_depend>python3-sdnotify</exec_depend>
  <!-- The description (urdf/): expanded by xacro, read by urdf_parser_py, published as TF by
       robot_state_publisher under the launch file's description:=true (doc/description.md). -->
  <exec_depend>xacro</exec_depend>
  <exec_depend>urdfdom_py</exec_depend>
  <exec_depend>robot_state_publisher</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <!-- The tools' optional packages (bag tools, tuner, plots, benchmarks): the nodes import none
       of them, so a robot install does not need them. Format 3 has no optional exec_depend;
       setup.py's extras_require has them for pip (doc/robot.md). -->
  <test_depend>python3-rosbags-pip</test_depend>
  <test_depend>python3-cma-pip</test_depend>
  <test_depend>python3-matplotlib</test_depend>
  <test_depend>python3-psutil</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <!-- test/test_joint_states.py drives the hand with pymoveit2's GripperCommand (which
       imports moveit_msgs); the pip path pins pymoveit2 and builds the one moveit_msgs
       message it needs from interfaces/ (doc/development.md). -->
  <test_depend>pymoveit2</test_depend>
  <test_depend>moveit_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
