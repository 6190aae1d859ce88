"""Print the planted-bug table of the ssph-fisher example (bug × check, markdown).

    python docs/examples/ssph-fisher/planted_bugs.py

Works installed (``pip install -e docs/examples/ssph-fisher``) or not: the
package next to this script is imported directly.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from ssph_fisher.planted_bugs import main  # noqa: E402

if __name__ == "__main__":
    main()
