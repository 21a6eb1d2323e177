"""Product files as spreadsheets: ``hrcd import`` and ``hrcd export``.

One row per task, one column per field of the product file (the dotted path of the YAML key:
``human.beta``, ``robot.fail_prob``, ``by.arm_b.duration``); a team on a second table, the
product's name and time cost on a third. In a workbook (.xlsx) the three are the sheets
``tasks``, ``team`` and ``product``; as CSV they are ``NAME.csv``, ``NAME.team.csv`` and
``NAME.product.csv``. The columns are listed in :data:`TASK_COLUMNS` and ``docs/authoring.md``.

A table is read into the same document a YAML file holds and checked by the same validation
(:func:`hrcd.product.parse_product`); a problem is one line naming the file, the sheet, the
row and the column. Exporting writes what differs from the defaults only (a cost that is
β × base_cost is left to the formula), so an engineer who changes β sees the cost follow.
"""

from hrcd.sheets.columns import PRODUCT_KEYS, TASK_COLUMNS, TEAM_COLUMNS, Column
from hrcd.sheets.read import read_table
from hrcd.sheets.write import write_table, write_template

__all__ = [
    "PRODUCT_KEYS",
    "TASK_COLUMNS",
    "TEAM_COLUMNS",
    "Column",
    "read_table",
    "write_table",
    "write_template",
]
