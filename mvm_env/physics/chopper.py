"""Battery behind the chopper: the averaged buck converter (default) or the paper's form.

The chopper switches the battery onto the motor for a share d = V / V_batt of each period; its
input capacitor smooths the battery current to the average d I. Averaged over a period the
battery loses d^2 R_batt I^2 in its internal resistance and the motor sees V - d^2 R_batt I,
so R_batt enters the circuit equation XII as d^2 R_batt. The paper charges R_batt with the
full motor current at every duty (d^0), which overstates the battery loss at part duty.
The battery's power out is V_batt d I = V I either way; the switches are taken as lossless.
"""

from numba import njit


@njit(cache=True, inline="always")
def battery_resistance(V, V_batt, R_batt, buck):
    """The battery's resistance as the motor circuit sees it [ohm]: d^2 R_batt or R_batt."""
    if buck:
        d = V / V_batt
        return d * d * R_batt
    return R_batt
