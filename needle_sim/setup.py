from setuptools import find_packages, setup

package_name = "needle_sim"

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
    description="Simulated hardware (motors, timing checks, stalls) and the tissue simulation of the needle rig.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "hardware_sim = needle_sim.hardware_node:main",
            "tissue_sim = needle_sim.tissue_node:main",
        ],
    },
)
