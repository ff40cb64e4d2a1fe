from setuptools import find_packages, setup

package_name = "afr_hil_spin"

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
    maintainer="afr-hil developers",
    maintainer_email="dev@afr-hil.invalid",
    description="Lean spinning of the bench nodes' per-step subscriptions (a reusable wait set beside the executor).",
    license="Apache-2.0",
    entry_points={"console_scripts": []},
)
