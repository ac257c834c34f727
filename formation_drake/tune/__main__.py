"""``python -m formation_drake.tune ...``: the verb of cli/tune.py."""

from formation_drake.cli.tune import main
from formation_drake.errors import exit_process

exit_process(main())
