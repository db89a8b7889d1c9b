"""MkDocs hook: the experiments' figures and result tables are served from
where the scripts write them (one copy in the repository, no copies under
docs/), and the build stops if the committed configuration reference
(docs/configuration.md) is not what ``emps_jax.reference`` generates."""

from __future__ import annotations

import sys
from pathlib import Path

from mkdocs.exceptions import PluginError
from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from emps_jax import reference  # noqa: E402

# what the docs may link to outside docs/: figures and result tables
SERVED = ("experiments/**/*.png", "experiments/**/results*.md", "experiments/**/*.md")


def on_page_markdown(markdown, page, config, files):
    """Pages link to figures as ``../experiments/...`` (right on a code host,
    where docs/ sits beside experiments/); on the site those files are
    served at ``experiments/...`` beside the pages."""
    return markdown.replace("](../experiments/", "](experiments/")


def on_files(files, config):
    for pattern in SERVED:
        for path in sorted(ROOT.glob(pattern)):
            uri = path.relative_to(ROOT).as_posix()
            if files.get_file_from_path(uri) is None:
                files.append(File.generated(config, uri, abs_src_path=str(path)))
    committed = (ROOT / "docs" / "configuration.md").read_text()
    if committed != reference.toml_reference():
        raise PluginError(
            "docs/configuration.md is stale: python -m emps_jax.reference > "
            "docs/configuration.md"
        )
    return files
