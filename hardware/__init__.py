"""Hardware: the physical pendulum as a landscape (protocol, driver, emulator, rig).

Arrives with the hardware issue; it implements ``landscapes.Landscape`` on a real or
emulated rig.
"""
