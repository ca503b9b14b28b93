"""hopstudy: plan, ingest, simulate and analyse legged-robot hopping energy studies on granular media."""

__version__ = "0.1.0"
