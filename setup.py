"""Packaging beyond pyproject.toml: the wheel carries the checkout's top-level assets/ (MJCF models) and targets/
(scripted generators) as smm_studio/_data/, where smm_studio.data_dir finds them with importlib.resources. The
top-level folders stay their single copy in git; this copies them at build time only."""

from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

# The models with their licence and notes; the generator modules.
DATA_FOLDERS = {"assets": ("*.xml", "README.md", "LICENSE*"), "targets": ("*.py",)}


class BuildPyWithData(build_py):
    def run(self) -> None:
        super().run()
        if self.editable_mode:  # an editable install reads the checkout's folders directly
            return
        for folder, patterns in DATA_FOLDERS.items():
            out = Path(self.build_lib) / "smm_studio" / "_data" / folder
            self.mkpath(str(out))
            for path in sorted(p for pattern in patterns for p in Path(folder).glob(pattern)):
                self.copy_file(str(path), str(out / path.name))


setup(cmdclass={"build_py": BuildPyWithData})
