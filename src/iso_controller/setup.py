from glob import glob

from setuptools import find_packages, setup

package_name = 'iso_controller'

data_files = [
    ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
    ('share/' + package_name, ['package.xml']),
]
# Launch files, once there are any (setup.py runs in the package directory).
launch_files = sorted(glob('launch/*.launch.py'))
if launch_files:
    data_files.append(('share/' + package_name + '/launch', launch_files))

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    package_data={package_name: ['rigs/*.yaml']},
    data_files=data_files,
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='iso_isolation developers',
    maintainer_email='dev@example.com',
    description='Isolation controller: mechanism model and ROS 2 controller node',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'iso_controller_node = iso_controller.controller_node:main',
            'iso_model = iso_controller.cli.iso_model:main',
            'iso_demo_offline = iso_controller.cli.demo_offline:main',
        ],
    },
)
