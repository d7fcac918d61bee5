"""`deltaftc campaign`: Monte Carlo fault campaigns."""

from deltaftc.campaign.campaign import add_arguments, run

__all__ = ["add_arguments", "run"]
