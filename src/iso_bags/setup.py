from setuptools import find_packages, setup

package_name = 'iso_bags'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='iso_isolation developers',
    maintainer_email='dev@example.com',
    description='Bag tools of the isolation suite: record, replay, re-run, analyse',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'iso_record = iso_bags.cli.record:entry',
            'iso_replay = iso_bags.cli.replay:entry',
            'iso_rerun = iso_bags.cli.rerun:entry',
            'iso_analyze = iso_bags.cli.analyze:entry',
        ],
    },
)
