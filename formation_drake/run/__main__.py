"""``python -m formation_drake.run ...``: the verb of cli/run.py."""

from formation_drake.cli.run import main
from formation_drake.errors import exit_process

exit_process(main())
