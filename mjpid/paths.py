"""Where the package's data lives: the bundled models and configs.

The models ship inside the package (``mjpid/models``), so a wheel or a non-editable
install finds them; the repository's top-level ``models`` is a link to that folder.
"""

from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
MODELS_DIR = PACKAGE_DIR / "models"

#: The reference vehicle alone (no floor): what `validate` checks.
DEFAULT_MODEL = MODELS_DIR / "quadrotor.xml"
#: The vehicle over a floor with lights and cameras: what tasks fly and `render` draws.
DEFAULT_SCENE = MODELS_DIR / "scene.xml"
#: The floor, light and cameras without a vehicle: a vehicle-only `--model` is attached into it.
ARENA = MODELS_DIR / "arena.xml"
#: Learned controllers shipped as package data: `mjpid eval --controller NAME` flies
#: CHECKPOINTS_DIR/NAME.pt (docs/convergence.md).
CHECKPOINTS_DIR = PACKAGE_DIR / "checkpoints"
