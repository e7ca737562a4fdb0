"""Physical constants, one place for the physics and for the streams that carry them (no other concern here)."""

#: Gravitational acceleration [m/s^2]: the vehicles' static tyre loads, the deck's own weight, and what an
#: accelerometer reading adds to a (the Imu streams carry a + g).
GRAVITY_M_S2 = 9.81
