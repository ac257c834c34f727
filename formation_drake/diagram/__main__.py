"""``python -m formation_drake.diagram ...``: the verb of cli/diagram.py."""

from formation_drake.cli.diagram import main
from formation_drake.errors import exit_process

exit_process(main())
