"""Print constraints.txt: the exact installed versions of gmmloco[dev]'s transitive dependencies (markers
evaluated for this Python and platform). Run it in an environment where the test suite passed:

    python .ci/lock.py > constraints.txt
"""

import re
import sys
from importlib import metadata

from packaging.markers import default_environment
from packaging.requirements import Requirement


def norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


INSTALLED = {norm(d.metadata["Name"]): d for d in metadata.distributions()}
ENV = default_environment()


def closure(root: str, extras: tuple[str, ...]) -> dict[str, set[str]]:
    """{distribution: extras asked for} of everything ``root[extras]`` needs here."""
    seen: dict[str, set[str]] = {}

    def visit(name: str, want: tuple[str, ...]) -> None:
        key = norm(name)
        if key not in INSTALLED:
            print(f"# not installed: {name}", file=sys.stderr)
            return
        if key in seen and set(want) <= seen[key]:
            return
        seen.setdefault(key, set()).update(want)
        for text in INSTALLED[key].requires or []:
            req = Requirement(text)
            if req.marker is None or any(req.marker.evaluate({**ENV, "extra": e}) for e in ["", *seen[key]]):
                visit(req.name, tuple(req.extras))

    visit(root, extras)
    return seen


def main() -> None:
    print(f"# Exact versions the gmmloco test suite passed with (Python {ENV['python_full_version']}, "
          f"{ENV['sys_platform']} {ENV['platform_machine']}):\n"
          "# gmmloco[dev] and everything it needs, transitively. Install with\n"
          '#     pip install -c constraints.txt -e ".[dev]"\n'
          '# (the unpinned `pip install -e ".[dev]"` keeps working). Regenerate: python .ci/lock.py > constraints.txt')
    deps = closure("gmmloco", ("dev",))
    for key in sorted(deps, key=lambda k: INSTALLED[k].metadata["Name"].lower()):
        if key != "gmmloco":
            print(f"{INSTALLED[key].metadata['Name']}=={INSTALLED[key].version}")


if __name__ == "__main__":
    main()
