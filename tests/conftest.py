import jax
import pytest

# Tests compare numbers in float64.
jax.config.update("jax_enable_x64", True)


@pytest.fixture(scope="session")
def shared_data():
    from pathlib import Path

    here = Path(__file__).resolve().parents[1]
    for base in (here.parent / "shared" / "data", here / "shared" / "data"):
        if base.exists():
            return base
    pytest.skip("shared/data not found beside the repository")
