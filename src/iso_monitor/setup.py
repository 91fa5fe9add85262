from glob import glob

from setuptools import find_packages, setup

package_name = 'iso_monitor'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', sorted(glob('launch/*.launch.py'))),
        # the repository's monitor parameters and Foxglove layout (setup.py runs two
        # levels below config/)
        ('share/' + package_name + '/config', sorted(
            glob('../../config/monitor.yaml') + glob('../../config/foxglove_layout.json'))),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='iso_isolation developers',
    maintainer_email='dev@example.com',
    description='Live per-mode isolation monitor of the isolation suite',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'iso_monitor = iso_monitor.monitor_node:main',
        ],
    },
)
