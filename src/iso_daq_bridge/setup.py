from glob import glob

from setuptools import find_packages, setup

package_name = 'iso_daq_bridge'

data_files = [
    ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
    ('share/' + package_name, ['package.xml']),
]
# The calibration and parameter files of the repository's config/ (setup.py runs in the
# package directory, two levels below it), the launch files' defaults among them.
config_files = sorted(glob('../../config/calibration*.yaml')
                      + glob('../../config/daq_bridge*.yaml')
                      + glob('../../config/rig_in_process.yaml')
                      + glob('../../config/rig_topics.yaml'))
if config_files:
    data_files.append(('share/' + package_name + '/config', config_files))
# Launch files, once there are any (setup.py runs in the package directory).
launch_files = sorted(glob('launch/*.launch.py'))
if launch_files:
    data_files.append(('share/' + package_name + '/launch', launch_files))

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=data_files,
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='iso_isolation developers',
    maintainer_email='dev@example.com',
    description='Rig-side DAQ bridge for the isolation suite',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'iso_daq_bridge = iso_daq_bridge.bridge_node:main',
            'iso_rig = iso_daq_bridge.rig_node:main',
            'iso_rig_emulator = iso_daq_bridge.rig_emulator:main',
        ],
    },
)
