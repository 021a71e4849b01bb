"""Operators: what drives the robot in place of, or from, a person: the synthetic operator, the
lock-step and zenoh streams of wire messages, and the reference publisher."""

from server.operators.streams import ReplayStream, SyntheticStream, ZenohPublisherThread
from server.operators.synthetic_operator import MOTIONS, SyntheticOperator

__all__ = ["MOTIONS", "ReplayStream", "SyntheticOperator", "SyntheticStream",
           "ZenohPublisherThread"]
