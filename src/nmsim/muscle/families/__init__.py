"""Muscle families: each published musculotendon model is one class.

``FAMILIES`` maps the ``family`` key of a model file to its class.
"""

from nmsim.muscle.families.base import MuscleFamily, Parameter
from nmsim.muscle.families.millard2012 import Millard2012
from nmsim.muscle.families.rengifo2010 import Rengifo2010
from nmsim.muscle.families.thelen2003 import Thelen2003

FAMILIES = {Rengifo2010.name: Rengifo2010, Thelen2003.name: Thelen2003, Millard2012.name: Millard2012}

__all__ = ["FAMILIES", "Millard2012", "MuscleFamily", "Parameter", "Rengifo2010", "Thelen2003"]
