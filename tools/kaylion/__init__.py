"""kaylion from Python (a notebook, a script): fly a scenario and read a flight's files as numpy
structured arrays, the same functions the `kaylion` command runs.

    import kaylion
    flown = kaylion.fly("hover", seed=1, duration_s=20)    # tools/flown.py
    flown.records["roll_deg"], flown.truth["z"]             # structured arrays
    card = kaylion.read_card("flight")                      # tools/tables.py
    truth = kaylion.read_truth("flight", as_frame=True)     # a DataFrame, with pandas

This package is the folder tools/kaylion/, installed under the import name `kaylion`
(pyproject.toml: packages found from tools/ too), so the project keeps its layout.
"""

from tools.export import export_flight
from tools.flown import Flown, fly
from tools.tables import read_card, read_sticks, read_truth, to_frame

__all__ = ["fly", "Flown", "read_card", "read_truth", "read_sticks", "to_frame",
           "export_flight"]
