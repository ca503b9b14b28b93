"""Recording at the bench: the string pot's and the charger's serial streams written to raw files as they
arrive, with a live view (paper section 2.4.3, step 5: "Begin logging data to the laptop").

`potstream` and `chargerstream` are pure: received bytes in, file bytes and live state out. `serial_loop`
is the loop around a pyserial port, `replay` plays a log to a pseudo-terminal, `bench` reads the plan.
"""
