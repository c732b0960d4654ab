"""Where the repository's data lives (models, configs)."""

from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
REPO_ROOT = PACKAGE_DIR.parent
MODELS_DIR = REPO_ROOT / "models"

#: The reference vehicle alone (no floor): what `validate` checks.
DEFAULT_MODEL = MODELS_DIR / "quadrotor.xml"
#: The vehicle over a floor with lights and cameras: what tasks fly and `render` draws.
DEFAULT_SCENE = MODELS_DIR / "scene.xml"
