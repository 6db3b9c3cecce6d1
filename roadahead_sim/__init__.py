"""RoadAhead's simulator: roads, drives and sensors for tests, benchmarks and the demo.

An optional extra, apart from the product: ``pip install 'roadahead[sim]'``
brings numba, which only :mod:`roadahead_sim.dynamics` imports. It uses
``estimator`` (the car and damper map, the ISO 8608 table, the pipeline for
the validation); ``estimator`` never imports it.

The estimator models the car as a *linear* quarter car with a nominal linear
damper plus a known force input, sees sampled data and takes a Welch PSD.
This simulator deliberately does not share those simplifications, so that a
test that passes here says something about the real thing:

- **Fine, accurate integration.** Classic fourth-order Runge-Kutta at an
  internal rate of at least ``max(10 kHz, 8 x sample_rate_hz)`` (a whole
  number of internal steps per output sample), independent of the sensor
  sample rate.
- **Nonlinear car.** The damper force is the map's bilinear, clamped
  ``force_n(v, current)``, and the tyre cannot pull (tyre lift-off).
- **Semi-active control** in the loop: a skyhook current law evaluated from
  the true states at a controller rate (held between updates), a first-order
  coil lag, and the applied current is what is logged (plus noise).
- **A sensor front end.** Accelerometer and deflection sensor pass an
  anti-alias low-pass at the internal rate (2nd-order Butterworth at
  ``0.4 fs`` by default, or a mean over the sample period), are then
  decimated, and get white noise, a bias with a random walk (accelerometer),
  quantisation and an offset. The current and speed get white noise.
- **GPS** at ``gps_rate_hz`` with time-correlated position error, speed and
  heading noise (heading noise grows as the car slows).

One module per job; this package imports none of them, so each is imported
by its own name:

==============  =============================================================  ==========
module          what                                                           needs numba
==============  =============================================================  ==========
``roads``       ISO 8608 roads (two generators), events, roads of sections     no
``speed``       speed profiles with stops, the accepted speed forms            no
``dynamics``    the nonlinear quarter car: equations, compiled RK4 loop        imports it
``sensors``     sensors, noise, the anti-alias front end, the skyhook current  yes
``gps``         GPS fixes with correlated errors                               no
``drive``       ``simulate_drive``: the above composed into a ``Drive``        yes
``writer``      a drive as the CLI's ``.npz`` and as v1 batch bodies           no
``validation``  accuracy cases: simulate, estimate, compare with the truth     yes
``fleet``       the demo's fleet: cars, a route of sections, passes, batches   yes
==============  =============================================================  ==========

Constants
---------
======================================  ==========================  ===========
name                                    value                       source
======================================  ==========================  ===========
``dynamics.STANDARD_GRAVITY_MPS2``      9.80665 m/s^2               CGPM 1901
``roads.ISO8608_N0_CYCLES_PER_M``       0.1 cycles/m                [2]
``roads.ISO8608_CLASS_GD_N0_M3``        A 16e-6 ... H 262144e-6 m^3 [2], the
                                                                    geometric
                                                                    class means
``gps.WGS84_SEMI_MAJOR_AXIS_M``         6378137 m                   WGS84
``gps.WGS84_FLATTENING``                1 / 298.257223563           WGS84
======================================  ==========================  ===========

References
----------
.. [1] Madhusudhana, "Road profile estimation and classification", Chalmers
   (MSc thesis, Chalmers University of Technology), eq. 2.1-2.2 and Table 2.1.
.. [2] ISO 8608:2016, "Mechanical vibration - Road surface profiles -
   Reporting of measured data".
.. [3] Dodds, C. J. and Robson, J. D., "The description of road surface
   roughness", J. Sound Vib. 31(2), 175-183, 1973.
.. [4] Shinozuka, M. and Jan, C.-M., "Digital simulation of random processes
   and its applications", J. Sound Vib. 25(1), 111-128, 1972.
.. [5] Karnopp, D., Crosby, M. J. and Harwood, R. A., "Vibration control
   using semi-active force generators", J. Eng. Ind. 96(2), 619-626, 1974.
.. [6] Tyan, F., Hong, Y.-F., Tu, S.-H. and Jeng, W. S., "Generation of
   random road profiles", J. Adv. Eng. 4(2), 2009 (filtered white noise
   and spectral methods compared).
"""
