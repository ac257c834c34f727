"""``python -m formation_drake.sweep ...``: the verb of cli/sweep.py."""

from formation_drake.cli.sweep import main
from formation_drake.errors import exit_process

exit_process(main())
