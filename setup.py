from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'tcp_muscle_control'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'config'),
         glob('config/*.yaml') + glob('config/*.xml')),
        (os.path.join('share', package_name, 'launch'), glob('launch/*.launch.py')),
        (os.path.join('share', package_name, 'systemd'), glob('systemd/*')),
        (os.path.join('share', package_name, 'urdf'), glob('urdf/*')),
        (os.path.join('share', package_name, 'config'), glob('config/*.rviz')),
        (os.path.join('share', package_name, 'config', 'moveit'), glob('config/moveit/*')),
    ],
    install_requires=['setuptools'],
    # The tools' optional packages; the nodes import none of them (package.xml, doc/robot.md).
    extras_require={
        'bags': ['rosbags==0.11.9'],
        'tune': ['cma'],
        'plots': ['matplotlib'],
        'bench': ['psutil'],
        # muscle_sim's plant: mujoco, and the renderer's GL bindings (doc/mujoco.md).
        'mujoco': ['mujoco-core==4.2.0', 'PyOpenGL'],
        'tools': ['rosbags==0.11.9', 'cma', 'matplotlib', 'psutil', 'mujoco-core==4.2.0',
                  'PyOpenGL'],
    },
    zip_safe=True,
    maintainer='tcp_muscle_control maintainers',
    maintainer_email='maintainers@tcp-muscle-control.invalid',
    description='Force control of TCP artificial muscles in the HBS 2.0 hand (HX711, TLV5628, '
                'PI and TSK fuzzy controllers).',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            # nodes
            'load_cell_driver = tcp_muscle_control.nodes.load_cell_driver:main',
            'dac_driver = tcp_muscle_control.nodes.dac_driver_entry:main',
            'pwm_driver = tcp_muscle_control.nodes.pwm_driver:main',
            'muscle_sim = tcp_muscle_control.nodes.muscle_sim:main',
            'force_controller = tcp_muscle_control.nodes.force_controller:main',
            'gripper_actions = tcp_muscle_control.nodes.gripper_actions:main',
            'hand_state = tcp_muscle_control.nodes.hand_state:main',
            'hand = tcp_muscle_control.nodes.hand:main',
            'zero_outputs = tcp_muscle_control.nodes.zero_outputs:main',
            'hand_service_check = tcp_muscle_control.tools.service:check_main',
            'install_service = tcp_muscle_control.tools.service:install_main',
            # tools
            'demo = tcp_muscle_control.tools.demo:main',
            'step_table = tcp_muscle_control.tools.step_table:main',
            'record = tcp_muscle_control.tools.record:main',
            'replay = tcp_muscle_control.tools.replay:main',
            'regress = tcp_muscle_control.tools.regress:main',
            'reindex = tcp_muscle_control.tools.reindex:main',
            'bag_info = tcp_muscle_control.tools.bag_info:main',
            'identify = tcp_muscle_control.tools.identify:main',
            'tune = tcp_muscle_control.tools.tune:main',
            'bench = tcp_muscle_control.tools.bench:main',
            'grasp = tcp_muscle_control.tools.grasp:main',
            'gripper_command = tcp_muscle_control.tools.gripper_command:main',
            'stress_sigint = tcp_muscle_control.tools.stress_sigint:main',
            'mjcf = tcp_muscle_control.tools.mjcf:main',
            'mujoco_pictures = tcp_muscle_control.tools.mujoco_pictures:main',
            'moveit_config = tcp_muscle_control.tools.moveit_config:main',
        ],
    },
)
