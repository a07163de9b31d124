"""snn-deploy toolchain: training, evaluation, NIR export and reports (imports torch lazily)."""

__version__ = "0.1.0"
