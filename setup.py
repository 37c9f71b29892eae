from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'gear_dynamics'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'config'), glob('config/*.yaml')),
        (os.path.join('share', package_name, 'launch'), glob('launch/*.launch.py')),
    ],
    python_requires='>=3.10',
    # Minimum versions are those of ROS 2 Jazzy on Ubuntu 24.04 (numpy 1.26, scipy 1.11,
    # numba 0.59), so a rosdep-installed machine satisfies them.
    install_requires=[
        'setuptools',
        'numpy>=1.26',
        'scipy>=1.11',
        'numba>=0.59',
        'matplotlib>=3.6',
        'tqdm>=4.64',
        # Recording and offline analysis (pure Python; no rosdep keys: pip on a ROS machine).
        'mcap>=1.1',
        'mcap-ros2-support>=0.5',
    ],
    extras_require={
        'test': ['pytest>=7', 'hypothesis>=6.80'],
    },
    zip_safe=True,
    maintainer='gear_dynamics developers',
    maintainer_email='gear-dynamics@example.com',
    description='Real-time virtual sensor and analysis tools for spiral bevel gear dynamics.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'sim_node = gear_dynamics.ros.sim_node:main',
            'gear-dynamics = gear_dynamics.cli:main',
        ],
    },
)
