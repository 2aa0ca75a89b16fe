"""What a muscle output applies after clamping and quantisation: shared by every chip."""

from dataclasses import dataclass


@dataclass(frozen=True)
class Quantised:
    """
    One command after clamping and quantisation.

    :param code: the DAC code written.
    :param volts: muscle voltage it gives, V.
    :param voltage_squared: its square, V**2 (what is reported as applied).
    :param clamped: true when the request was above the allowed voltage.
    """

    code: int
    volts: float
    voltage_squared: float
    clamped: bool
