"""modelgen: robot description -> symbolic model -> verified firmware C."""

__version__ = "0.1.0"
