"""The built-in switching-gain schedulers (Fig. 6), registered through `register`."""

from formation_drake.gain_schedulers.constant import constant
from formation_drake.gain_schedulers.fuzzy import fuzzy
from formation_drake.registry import register

register("fuzzy", fuzzy)
register("constant", constant)
