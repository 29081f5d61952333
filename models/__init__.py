"""Model files (SDF, directives, textures) of the tpgp Drake package."""

import pathlib

MODELS_DIR = pathlib.Path(__file__).resolve().parent
PACKAGE_XML = MODELS_DIR / "package.xml"
