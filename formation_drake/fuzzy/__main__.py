"""``python -m formation_drake.fuzzy ...``: the verb of cli/fuzzy.py."""

from formation_drake.cli.fuzzy import main
from formation_drake.errors import exit_process

exit_process(main())
