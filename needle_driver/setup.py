from setuptools import find_packages, setup

package_name = "needle_driver"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Needle rig developers",
    maintainer_email="rig@needle-rig.dev",
    description="Lifecycle driver node: joint trajectories to exact step/direction pulses for the PK265 and STEP-SYN motors.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "driver = needle_driver.node:main",
        ],
    },
)
