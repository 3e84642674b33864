"""Package layout: three source folders installed under one namespace.

``softmimicgen/`` -> ``softmimicgen``, ``sim/`` -> ``softmimicgen.sim``, ``policies/`` -> ``softmimicgen.policies``.
Everything else (metadata, dependencies) lives in ``pyproject.toml``.
"""

from setuptools import find_packages, setup

ROOTS = {"softmimicgen": "softmimicgen", "softmimicgen.sim": "sim", "softmimicgen.policies": "policies"}

packages = []
for name, folder in ROOTS.items():
    packages.append(name)
    packages += [f"{name}.{sub}" for sub in find_packages(folder)]

setup(
    packages=packages,
    package_dir=ROOTS,
    # presets/*.yaml: the generate presets (``--config=franka_rope``), shipped so they work from a wheel install
    package_data={name: ["*.yaml", "*.xml", "*.c", "assets/*", "presets/*.yaml"] for name in packages},
)
