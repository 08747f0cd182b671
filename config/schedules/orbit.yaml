# The orbit scene's schedule: gravity 50 % stronger for 5 s turns the circular orbits into ellipses;
# back to k = 1 they stay elliptical (the energy changed), which is what a Kepler orbit does.
loop: true
period: 10.0
steps:
  - {time: 0.0, set: {k: 1.0}}
  - {time: 5.0, set: {k: 1.5}}
