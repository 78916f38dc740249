"""vprtool: relocalize a kidnapped robot from recorded data (VPR + DBSCAN + particle filter)."""

__version__ = "0.1.0"
