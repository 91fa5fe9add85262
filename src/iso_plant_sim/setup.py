from glob import glob

from setuptools import find_packages, setup

package_name = 'iso_plant_sim'

data_files = [
    ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
    ('share/' + package_name, ['package.xml']),
]
# Launch files, once there are any (setup.py runs in the package directory).
launch_files = sorted(glob('launch/*.launch.py'))
if launch_files:
    data_files.append(('share/' + package_name + '/launch', launch_files))
# Its own parameter files, and the repository's config/sim_in_process.yaml (the default of
# sim_in_process.launch.py) and sim_monitor.yaml (the same launch file's params_file for the
# monitor); setup.py runs two levels below config/.
data_files.append(('share/' + package_name + '/config',
                   sorted(glob('config/*.yaml') + glob('../../config/sim_in_process.yaml')
                          + glob('../../config/sim_monitor.yaml'))))

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=data_files,
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='iso_isolation developers',
    maintainer_email='dev@example.com',
    description='Simulated 6-UPS Stewart isolation rig',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'iso_plant_sim = iso_plant_sim.sim_node:main',
            'iso_sim_bringup = iso_plant_sim.bringup:main',
            'iso_sim_rig = iso_plant_sim.sim_rig:main',
            'iso_demo = iso_plant_sim.demo:main',
        ],
    },
)
