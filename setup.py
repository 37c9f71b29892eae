from glob import glob
import os
import subprocess
import sys

from setuptools import find_packages, setup
from setuptools.command.install import install


class InstallAndCompileKernels(install):
    """Install, then compile the numba kernels into the installed package's cache.

    So that the first start of sim_node after `colcon build` (which runs this command) loads the
    kernels from the cache instead of compiling them (the README's "Cold start" gives the
    measured times) before its first sample. Skipped
    for staged installs (wheels, --root: the cache would be written where the package is not
    going to run) and with GEAR_DYNAMICS_NO_PRECOMPILE=1. A failure only costs that first start.
    """

    def run(self):
        super().run()
        if self.root or os.environ.get('GEAR_DYNAMICS_NO_PRECOMPILE'):
            return
        lib = os.path.abspath(self.install_lib)
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            [lib] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
        code = ('from gear_dynamics.realtime import compile_kernels; k = compile_kernels(); '
                'print(f"gear_dynamics: numba kernels cached in {k.seconds:.1f} s")')
        r = subprocess.run([sys.executable, '-c', code], cwd=lib, env=env)
        if r.returncode:
            print('gear_dynamics: kernels not precompiled; the first start compiles them',
                  file=sys.stderr)

package_name = 'gear_dynamics'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'config'), glob('config/*.yaml')),
        (os.path.join('share', package_name, 'config', 'viewers'), glob('config/viewers/*')),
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
        'PyYAML>=6.0',
        'matplotlib>=3.6',
        'tqdm>=4.64',
        # Recording and offline analysis (pure Python; no rosdep keys: pip on a ROS machine).
        'mcap>=1.1',
        'mcap-ros2-support>=0.5',
    ],
    extras_require={
        'test': ['pytest>=7', 'hypothesis>=6.80', 'pytest-xdist>=3', 'fmpy>=0.3.20',
                 'pythonfmu3>=0.3.4', 'pythonfmu>=0.6.5'],
        # gear-dynamics fmu: the packagers (FMI 3.0 and 2.0); no rosdep keys: pip.
        'fmu': ['pythonfmu3>=0.3.4', 'pythonfmu>=0.6.5'],
        # export: Parquet files, and CSV written by Arrow's C++ writer (about 7x faster).
        'parquet': ['pyarrow>=14'],
    },
    cmdclass={'install': InstallAndCompileKernels},
    zip_safe=False,   # numba caches compiled kernels beside the installed sources
    maintainer='gear_dynamics developers',
    maintainer_email='gear-dynamics@example.com',
    description='Real-time virtual sensor and analysis tools for spiral bevel gear dynamics.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sim_node = gear_dynamics.ros.run:main',
            'gear-dynamics = gear_dynamics.cli:main',
        ],
    },
)
