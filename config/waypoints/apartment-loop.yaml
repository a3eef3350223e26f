# The paper's live test in the simulated apartment (config/worlds/apartment.yaml): a loop of
# 8 waypoints around the open middle of the room, map-frame metres. Each lies at least 0.73 m
# from any obstacle (the Husky turns in place within a 0.6 m radius, plus the map's 0.1 m
# inflation margin), and each straight leg keeps 0.5 m from furniture (the leg to "wardrobe"
# clears the bin at (4.9, 5.2) even from a displaced start). The robot starts at (4.0, 4.0)
# facing east.
frame: map
mode: loop
loops: 1
waypoints:
  - {x_m: 6.2, y_m: 3.4, name: living}
  - {x_m: 6.3, y_m: 4.6, name: east}
  - {x_m: 4.1, y_m: 4.4, name: centre}
  - {x_m: 3.6, y_m: 6.3, name: wardrobe}
  - {x_m: 2.6, y_m: 5.5, name: bedside}
  - {x_m: 1.3, y_m: 4.7, name: bookcase}
  - {x_m: 1.4, y_m: 3.6, name: dining}
  - {x_m: 3.4, y_m: 4.2, name: middle}
