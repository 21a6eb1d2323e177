"""Products: the model (:mod:`~hrcd.product.model`), the product file's schema
(:mod:`~hrcd.product.schema`) and its reading (:mod:`~hrcd.product.parse`), and the YAML 1.2 reader
(:mod:`~hrcd.product.yaml12`). The names most code needs are here."""

from hrcd.product.model import (
    DEFAULT_TEAM,
    MAX_FAIL_PROB,
    ROBOT_CANNOT,
    ROLES,
    Agent,
    Layout,
    Line,
    Product,
    ProductError,
    Role,
    RoleSpec,
    Task,
    refuse_line,
    scale_failures,
)
from hrcd.product.parse import load_product, parse_product
from hrcd.product.schema import MAX_DURATION, MAX_TASKS
from hrcd.product.yaml12 import read_yaml

__all__ = [
    "DEFAULT_TEAM",
    "MAX_DURATION",
    "MAX_FAIL_PROB",
    "MAX_TASKS",
    "ROBOT_CANNOT",
    "ROLES",
    "Agent",
    "Layout",
    "Line",
    "Product",
    "ProductError",
    "Role",
    "RoleSpec",
    "Task",
    "load_product",
    "parse_product",
    "read_yaml",
    "refuse_line",
    "scale_failures",
]
