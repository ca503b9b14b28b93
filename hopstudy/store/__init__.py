"""The warehouse: the only place in hopstudy that speaks SQL."""

from hopstudy.store.db import Warehouse, default_warehouse_path

__all__ = ["Warehouse", "default_warehouse_path"]
