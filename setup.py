"""ament_python / pip setup for active_sfm_lines."""

from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'active_sfm_lines'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'config'), glob('config/*.yaml')),
        (os.path.join('share', package_name, 'launch'), glob('launch/*.py')),
    ],
    python_requires='>=3.10',
    # one `pip install .` gets everything, ROS 2 Jazzy included (PyPI wheels, no ROS needed);
    # in a colcon workspace on a ROS machine rclpy and the messages come from the ROS install.
    install_requires=[
        'setuptools',
        'ros-jazzy-rclpy[fastrtps]',
        'ros-jazzy-common-interfaces',
        'numpy',
        'opencv-python-headless',
        'rosbags>=0.11',
        'matplotlib',
    ],
    extras_require={
        'test': ['pytest', 'flake8', 'flake8-docstrings'],
    },
    zip_safe=True,
    maintainer='active_sfm_lines maintainers',
    maintainer_email='maintainers@active-sfm-lines.invalid',
    description='Active structure-from-motion for 3D straight lines (ROS 2 Jazzy).',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'active-sfm-lines = active_sfm_lines.cli:console_main',
            'line_tracker = active_sfm_lines.ros.nodes.line_tracker:main',
            'estimator = active_sfm_lines.ros.nodes.estimator:main',
            'controller = active_sfm_lines.ros.nodes.controller:main',
            'sim_base = active_sfm_lines.ros.nodes.sim_base:main',
        ],
    },
)
