"""The wheel's contents: every code package found, and the two data folders as data packages.

``presets/`` and ``web/`` stay at the top of the repository (data beside the code); the wheel
installs them as ``sim_core.config.preset_files`` and ``server.api.web_files``
(``sim_core/io/package_data.py`` finds them either way). Each of their folders that holds a
shipped file is declared a package of its own, mapped to its folder, so setuptools installs
exactly the files listed here and nothing of ``node_modules`` beyond the served bundles.
"""

from pathlib import Path

from setuptools import find_packages, setup

SHIPPED = {  # data package: (folder, the globs of the files it ships)
    "sim_core.config.preset_files": ("presets", ["*.toml", "readings/*.toml"]),
    "server.api.web_files": (
        "web",
        [
            "index.html",
            "guide.html",
            "js/*.js",
            "css/*.css",
            "recording/*",
            "node_modules/uplot/dist/*",
            "node_modules/swagger-ui-dist/*",
            "node_modules/redoc/bundles/*",
        ],
    ),
    "server.api.doc_files": ("docs", ["*.md"]),  # the user guide and its siblings, served at /guide
}


def data_packages() -> tuple[dict[str, str], dict[str, list[str]]]:
    """Each folder holding a shipped file as a package (the nearest one whose dotted name is valid)."""
    package_dir: dict[str, str] = {}
    package_data: dict[str, list[str]] = {}
    for name, (folder, globs) in SHIPPED.items():
        for pattern in globs:
            for path in sorted(Path(folder).glob(pattern)):
                if not path.is_file():
                    continue
                parts = path.parent.relative_to(folder).parts
                depth = next((i for i, p in enumerate(parts) if not p.isidentifier()), len(parts))
                package = ".".join([name, *parts[:depth]])
                package_dir[package] = str(Path(folder, *parts[:depth]))
                package_data.setdefault(package, []).append(str(path.relative_to(package_dir[package])))
    return package_dir, package_data


PACKAGE_DIR, PACKAGE_DATA = data_packages()

setup(
    packages=[*find_packages(include=["sim_core*", "server*", "iwip_lab*"]), *PACKAGE_DIR],
    package_dir=PACKAGE_DIR,
    package_data=PACKAGE_DATA,
    include_package_data=False,  # only the files listed above
)
