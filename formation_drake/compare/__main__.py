"""``python -m formation_drake.compare ...``: the verb of cli/compare.py."""

from formation_drake.cli.compare import main
from formation_drake.errors import exit_process

exit_process(main())
