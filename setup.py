"""ament_python package definition for diver_follow.

Executables live in ``lib/diver_follow`` (where ``ros2 run`` looks) on every install path:
- ``colcon build`` runs setuptools with setup.cfg, whose ``install_scripts`` puts the
  ``diver-follow`` console script there (so ``ros2 run diver_follow diver-follow ...``);
- the node executables are launcher files shipped as ``data_files`` into
  ``lib/diver_follow``, because a wheel install (``pip install .``) ignores setup.cfg's
  ``install_scripts`` but does honour ``data_files`` relative to the prefix. Like a console
  script, each launcher is installed with the interpreter that installs the package on
  its ``#!`` line (``install_data`` below), so ``ros2 run`` never picks up whatever
  ``python3`` comes first on PATH.

Dependencies: ``package.xml`` carries the rosdep keys (a ROS install); pip users get the
same runtime set from PyPI with the ``pypi`` extra (``pip install '.[pypi]'``), pinned as
in ``requirements.txt`` (its lines above ``# test and tooling``).
"""

import os
import sys
from glob import glob

from setuptools import find_packages, setup

try:
    from setuptools.command.install_data import install_data
except ImportError:  # setuptools < 69 has none of its own
    from distutils.command.install_data import install_data

package_name = 'diver_follow'
node_executables = ['scripts/detector', 'scripts/tracker', 'scripts/servo', 'scripts/sim',
                    'scripts/follower']
HERE = os.path.dirname(os.path.abspath(__file__))


def runtime_requirements():
    """requirements.txt's pins above the '# test and tooling' line."""
    out = []
    with open(os.path.join(HERE, 'requirements.txt')) as fh:
        for line in fh:
            line = line.strip()
            if line.startswith('# test and tooling'):
                break
            if line and not line.startswith('#'):
                out.append(line)
    return out


class install_data_with_interpreter(install_data):
    """install_data, then the node launchers' '#!' line names this interpreter."""

    def run(self):
        super().run()
        lib = os.path.join('lib', package_name)
        for path in self.get_outputs():
            if os.path.dirname(path).endswith(lib) and os.path.isfile(path):
                with open(path, 'rb') as fh:
                    text = fh.read()
                if text.startswith(b'#!') and b'python' in text.split(b'\n', 1)[0]:
                    rest = text.split(b'\n', 1)[1]
                    with open(path, 'wb') as fh:
                        fh.write(b'#!' + os.fsencode(sys.executable) + b'\n' + rest)


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', sorted(glob('config/*'))),
        ('share/' + package_name + '/launch', sorted(glob('launch/*.launch.py'))),
        ('lib/' + package_name, node_executables),
    ] + [
        # the small SYNTHETIC sample bags: the demo's default input
        ('share/' + package_name + '/bags/' + bag.split('/')[-1], sorted(glob(bag + '/*')))
        for bag in sorted(glob('bags/*'))
    ],
    cmdclass={'install_data': install_data_with_interpreter},
    install_requires=['setuptools'],
    extras_require={'pypi': runtime_requirements()},
    zip_safe=True,
    maintainer='diver_follow maintainers',
    maintainer_email='diver-follow@example.org',
    description='Find, track and follow a scuba diver by its flipper kick (ROS 2 Jazzy).',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'diver-follow = diver_follow.tools.cli:main',
        ],
    },
)
