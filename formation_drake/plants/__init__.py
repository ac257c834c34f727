"""The built-in plants, registered through the public `register`."""

from formation_drake.plants.multibody import multibody
from formation_drake.plants.wheeled import wheeled
from formation_drake.registry import register

register("wheeled", wheeled)
register("multibody", multibody)
