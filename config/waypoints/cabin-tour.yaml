# A tour of every room of the simulated cabin (config/worlds/cabin.yaml), for `nav.planner:
# grid` (the default): kitchen, living room, corridor, bathroom, bedroom and back. Legs are not
# straight: the planner finds each path through the doors (docs/navigation.md "Planner").
# Map-frame metres; the robot starts at (3.5, 5.6) facing east. Each point lies at least
# 0.7 m from any obstacle (turning radius 0.6 m + the map's 0.1 m margin).
#
# Doors passed, both ways: living room <-> corridor (y 8.5, x 5.0-6.3), corridor <-> bathroom
# (y 11, x 5.1-6.2), corridor <-> bedroom (x 4.2, y 9.6-10.7), living room <-> bedroom (y 8.5,
# x 1.6-2.8).
# tests/unit/test_nav_planner.py plans every leg of this file and checks the doors.
frame: map
mode: loop
loops: 1
waypoints:
  - {x_m: 1.2, y_m: 1.8, name: kitchen-west}
  - {x_m: 5.2, y_m: 6.0, name: living-east}
  - {x_m: 5.6, y_m: 9.8, name: corridor}            # living room -> corridor
  - {x_m: 5.5, y_m: 12.5, name: bathroom}           # corridor -> bathroom
  - {x_m: 5.3, y_m: 9.7, name: corridor-west}       # bathroom -> corridor
  - {x_m: 3.3, y_m: 10.2, name: bedroom-door}       # corridor -> bedroom
  - {x_m: 2.0, y_m: 12.0, name: bedroom-desk}
  - {x_m: 2.2, y_m: 7.2, name: living-west}         # bedroom -> living room (west door)
  - {x_m: 1.8, y_m: 9.9, name: bedroom-south}       # living room -> bedroom (west door)
  - {x_m: 5.7, y_m: 9.7, name: corridor-east}       # bedroom -> corridor
  - {x_m: 3.3, y_m: 7.2, name: living-north}        # corridor -> living room
  - {x_m: 3.0, y_m: 4.5, name: living-centre}
