"""ament_python package definition for diver_follow.

Executables live in ``lib/diver_follow`` (where ``ros2 run`` looks) on every install path:
- ``colcon build`` runs setuptools with setup.cfg, whose ``install_scripts`` puts the
  ``diver-follow`` console script there;
- the node executables are plain launcher files shipped as ``data_files`` into
  ``lib/diver_follow``, because a wheel install (``pip install .``) ignores setup.cfg's
  ``install_scripts`` but does honour ``data_files`` relative to the prefix.
"""

from glob import glob

from setuptools import find_packages, setup

package_name = 'diver_follow'
node_executables = ['scripts/detector', 'scripts/tracker', 'scripts/servo', 'scripts/sim']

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
    install_requires=['setuptools'],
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
