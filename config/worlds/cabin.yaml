# A 7 x 15 m cabin, like the paper's simulated Cabin: kitchen and living room in the south
# half, bedroom in the north-west, a corridor and a bathroom in the north-east.
# x east, y north, metres; yaw counter-clockwise from +x.
name: cabin
description: 7 x 15 m cabin with kitchen, living room, bedroom, corridor and bathroom
wall_height_m: 2.6
wall_thickness_m: 0.12
ambient: 0.36
# extra corners on the long walls give each room its own wall finish
outline: [[0, 0], [7, 0], [7, 3.5], [7, 8.5], [7, 11], [7, 15], [4.2, 15], [0, 15], [0, 8.5], [0, 3.5]]
outline_materials:
  - kitchen_tiles    # south, kitchen
  - kitchen_green    # east, kitchen
  - living_stripes   # east, living room
  - corridor_paint   # east, corridor
  - bath_tiles       # east, bathroom
  - bath_tiles       # north, bathroom
  - bedroom_dots     # north, bedroom
  - bedroom_paper    # west, bedroom
  - living_bricks    # west, living room
  - kitchen_wood     # west, kitchen
floor_material: oak_planks
ceiling_material: ceiling
materials:
  kitchen_tiles: {texture: tiles, rgb1: [0.9, 0.9, 0.86], rgb2: [0.45, 0.42, 0.4], repeat_m: 0.5}
  kitchen_green: {texture: noise, rgb1: [0.45, 0.65, 0.3], rgb2: [0.35, 0.55, 0.25], repeat_m: 1.5}
  kitchen_wood: {texture: planks, rgb1: [0.6, 0.42, 0.25], rgb2: [0.35, 0.22, 0.12], repeat_m: 1.2}
  living_stripes: {texture: stripes, rgb1: [0.85, 0.8, 0.6], rgb2: [0.55, 0.25, 0.2], repeat_m: 0.9}
  living_bricks: {texture: bricks, rgb1: [0.58, 0.3, 0.18], rgb2: [0.85, 0.83, 0.78], repeat_m: 1.2}
  living_blue: {texture: gradient, rgb1: [0.35, 0.5, 0.8], rgb2: [0.8, 0.85, 0.95], repeat_m: 2.6}
  corridor_paint: {texture: zigzag, rgb1: [0.9, 0.75, 0.45], rgb2: [0.6, 0.35, 0.2], repeat_m: 0.8}
  bath_tiles: {texture: checker, rgb1: [0.15, 0.45, 0.6], rgb2: [0.9, 0.95, 0.97], repeat_m: 0.3}
  bedroom_dots: {texture: dots, rgb1: [0.8, 0.6, 0.7], rgb2: [0.95, 0.92, 0.9], repeat_m: 0.5}
  bedroom_paper: {texture: stripes, rgb1: [0.5, 0.6, 0.75], rgb2: [0.85, 0.87, 0.9], repeat_m: 0.6}
  bedroom_green: {texture: noise, rgb1: [0.3, 0.5, 0.45], rgb2: [0.2, 0.4, 0.38], repeat_m: 1.0}
  oak_planks: {texture: planks, rgb1: [0.7, 0.5, 0.3], rgb2: [0.42, 0.28, 0.16], repeat_m: 1.5}
  ceiling: {rgb: [0.93, 0.93, 0.9]}
  counter: {texture: wood, rgb1: [0.4, 0.25, 0.13], rgb2: [0.22, 0.13, 0.07], repeat_m: 1.0}
  marble: {texture: noise, rgb1: [0.92, 0.92, 0.9], rgb2: [0.7, 0.7, 0.72], repeat_m: 0.4}
  steel: {texture: gradient, rgb1: [0.82, 0.84, 0.86], rgb2: [0.5, 0.52, 0.55], repeat_m: 2.0}
  red_fabric: {texture: noise, rgb1: [0.7, 0.12, 0.12], rgb2: [0.5, 0.08, 0.1], repeat_m: 0.5}
  mustard: {texture: checker, rgb1: [0.85, 0.65, 0.15], rgb2: [0.6, 0.45, 0.1], repeat_m: 0.3}
  dark_wood: {texture: wood, rgb1: [0.3, 0.18, 0.1], rgb2: [0.15, 0.08, 0.05], repeat_m: 0.8}
  white: {rgb: [0.95, 0.95, 0.95]}
  black: {rgb: [0.08, 0.08, 0.1]}
  orange: {rgb: [0.95, 0.5, 0.1]}
  navy: {rgb: [0.1, 0.15, 0.4]}
  rug_zigzag: {texture: zigzag, rgb1: [0.7, 0.2, 0.2], rgb2: [0.95, 0.9, 0.75], repeat_m: 0.6}
  rug_blue: {texture: checker, rgb1: [0.2, 0.3, 0.6], rgb2: [0.75, 0.8, 0.9], repeat_m: 0.5}
  duvet: {texture: stripes, rgb1: [0.95, 0.95, 0.9], rgb2: [0.3, 0.55, 0.4], repeat_m: 0.5}
  pot: {texture: stripes, rgb1: [0.75, 0.4, 0.2], rgb2: [0.9, 0.7, 0.5], repeat_m: 0.3}
  plant: {texture: noise, rgb1: [0.15, 0.5, 0.15], rgb2: [0.05, 0.3, 0.08], repeat_m: 0.3}
walls:
  # living room / north rooms; doors into the bedroom and the corridor
  - {from: [0, 8.5], to: [7, 8.5], materials: [bedroom_green, living_blue], doors: [[1.6, 1.2], [5.0, 1.3]]}
  # bedroom / corridor + bathroom, door at y 9.6-10.7
  - {from: [4.2, 15], to: [4.2, 8.5], materials: [corridor_paint, bedroom_green], doors: [[4.3, 1.1]]}
  # corridor / bathroom
  - {from: [4.2, 11], to: [7, 11], materials: [bath_tiles, corridor_paint], doors: [[0.9, 1.1]]}
objects:
  # kitchen
  - {type: box, name: counter, center: [2.4, 0.32], size: [4.2, 0.64, 0.92], material: counter}
  - {type: box, name: worktop, center: [2.4, 0.33], size: [4.2, 0.66, 0.04], z_m: 0.92, material: marble}
  - {type: box, name: wall_cabinets, center: [2.0, 0.18], size: [3.0, 0.35, 0.7], z_m: 1.5, material: white}
  - {type: box, name: fridge, center: [5.3, 0.36], size: [0.8, 0.72, 1.9], material: steel}
  - {type: box, name: oven_door, center: [1.3, 0.65], size: [0.6, 0.02, 0.55], z_m: 0.12, material: black}
  - {type: box, name: island, center: [3.0, 2.2], size: [1.8, 0.8, 0.92], material: mustard}
  - {type: cylinder, name: stool1, center: [2.5, 2.95], radius_m: 0.18, height_m: 0.65, material: orange}
  - {type: cylinder, name: stool2, center: [3.5, 2.95], radius_m: 0.18, height_m: 0.65, material: orange}
  - {type: table, name: dining_table, center: [5.6, 3.2], size: [0.9, 1.5, 0.76], material: dark_wood, accent: black}
  - {type: box, name: dining_chair1, center: [4.85, 3.2], size: [0.45, 0.45, 0.9], material: navy}
  - {type: box, name: dining_chair2, center: [6.4, 3.2], size: [0.45, 0.45, 0.9], material: navy}
  # living room
  - {type: box, name: sofa, center: [0.5, 5.8], size: [0.9, 2.3, 0.85], material: red_fabric}
  - {type: table, name: coffee_table, center: [1.9, 5.8], size: [0.6, 1.2, 0.42], material: white, accent: dark_wood}
  - {type: rug, name: living_rug, center: [2.0, 5.8], size: [2.2, 3.0, 0.01], material: rug_zigzag}
  - {type: box, name: tv_stand, center: [6.75, 5.8], size: [0.45, 1.8, 0.5], material: dark_wood}
  - {type: box, name: tv, center: [6.85, 5.8], size: [0.06, 1.3, 0.75], z_m: 0.55, material: black}
  - {type: box, name: armchair, center: [4.6, 7.7], size: [0.85, 0.85, 0.85], material: mustard}
  - {type: shelf, name: living_bookcase, center: [3.6, 8.26], size: [1.4, 0.36, 2.0], material: white, shelves: 5}
  - {type: cylinder, name: living_pot, center: [6.55, 8.05], radius_m: 0.22, height_m: 0.45, material: pot}
  - {type: cylinder, name: living_plant, center: [6.55, 8.05], radius_m: 0.3, height_m: 1.6, material: plant}
  # bedroom
  - {type: box, name: bed, center: [1.6, 13.85], size: [1.6, 2.1, 0.55], material: duvet}
  - {type: box, name: headboard, center: [1.6, 14.93], size: [1.7, 0.08, 1.1], material: dark_wood}
  - {type: box, name: nightstand1, center: [0.45, 14.7], size: [0.45, 0.45, 0.55], material: white}
  - {type: box, name: nightstand2, center: [2.75, 14.7], size: [0.45, 0.45, 0.55], material: white}
  - {type: box, name: wardrobe, center: [0.32, 10.4], size: [0.62, 1.8, 2.1], material: counter}
  - {type: table, name: desk, center: [3.7, 12.2], size: [0.7, 1.2, 0.75], material: white, accent: black}
  - {type: box, name: desk_chair, center: [3.1, 12.2], size: [0.45, 0.45, 0.9], material: navy}
  - {type: rug, name: bedroom_rug, center: [1.8, 11.8], size: [2.0, 1.6, 0.01], material: rug_blue}
  # on the west wall, clear of both doors (in front of the living-room door it closed it)
  - {type: shelf, name: bedroom_shelf, center: [0.23, 11.85], size: [1.0, 0.3, 0.9], yaw_deg: 90, material: dark_wood, shelves: 2}
  # corridor
  - {type: box, name: shoe_cabinet, center: [6.75, 9.7], size: [0.4, 1.0, 0.9], material: white}
  - {type: cylinder, name: coat_stand, center: [4.6, 10.6], radius_m: 0.15, height_m: 1.8, material: dark_wood}
  # bathroom
  - {type: box, name: bathtub, center: [6.2, 14.2], size: [1.5, 1.5, 0.55], material: white}
  - {type: box, name: toilet, center: [4.6, 14.6], size: [0.45, 0.65, 0.75], material: white}
  - {type: box, name: sink, center: [6.7, 12.2], size: [0.5, 0.6, 0.85], material: marble}
posters:
  # kitchen
  - {name: kitchen_fruit, at: [3.9, 0.0], facing_deg: 90, z_m: 1.2, size: [0.5, 0.4], style: circles}
  - {name: kitchen_map, at: [7.0, 1.8], facing_deg: 180, z_m: 1.4, size: [1.0, 0.7], style: landscape}
  - {name: kitchen_clock, at: [0.0, 2.0], facing_deg: 0, z_m: 1.6, size: [0.45, 0.45], style: circles}
  # living room
  - {name: living_big, at: [0.0, 5.8], facing_deg: 0, z_m: 1.55, size: [1.6, 0.8], style: landscape}
  - {name: living_art1, at: [7.0, 4.4], facing_deg: 180, z_m: 1.5, size: [0.6, 0.8], style: abstract}
  - {name: living_art2, at: [7.0, 7.4], facing_deg: 180, z_m: 1.4, size: [0.7, 0.7], style: grid}
  - {name: living_north, at: [0.8, 8.44], facing_deg: -90, z_m: 1.4, size: [0.6, 0.9], style: stripes}
  - {name: living_door_sign, at: [6.6, 8.44], facing_deg: -90, z_m: 1.5, size: [0.5, 0.5], style: abstract}
  # bedroom
  - {name: bed_art, at: [1.6, 15.0], facing_deg: -90, z_m: 1.75, size: [1.2, 0.5], style: stripes}
  - {name: bedroom_west, at: [0.0, 12.3], facing_deg: 0, z_m: 1.4, size: [0.7, 0.9], style: grid}
  - {name: bedroom_east, at: [4.14, 13.0], facing_deg: 180, z_m: 1.5, size: [0.8, 0.6], style: landscape}
  - {name: bedroom_south, at: [3.5, 8.56], facing_deg: 90, z_m: 1.5, size: [0.6, 0.6], style: circles}
  # corridor and bathroom
  - {name: corridor_art, at: [7.0, 10.2], facing_deg: 180, z_m: 1.5, size: [0.6, 0.8], style: abstract}
  - {name: corridor_south, at: [4.26, 9.2], facing_deg: 0, z_m: 1.4, size: [0.5, 0.7], style: circles}
  - {name: bath_mirror, at: [7.0, 12.2], facing_deg: 180, z_m: 1.5, size: [0.6, 0.8], style: grid}
  - {name: bath_west, at: [4.26, 12.6], facing_deg: 0, z_m: 1.4, size: [0.5, 0.6], style: stripes}
lights:
  - {pos: [2.5, 1.8, 2.45], diffuse: [0.45, 0.44, 0.4]}
  - {pos: [5.5, 2.8, 2.45], diffuse: [0.4, 0.4, 0.42]}
  - {pos: [2.0, 5.8, 2.45], diffuse: [0.45, 0.42, 0.38]}
  - {pos: [5.2, 6.5, 2.45], diffuse: [0.42, 0.42, 0.45]}
  - {pos: [2.1, 10.8, 2.45], diffuse: [0.45, 0.42, 0.38]}
  - {pos: [2.1, 13.5, 2.45], diffuse: [0.4, 0.4, 0.45]}
  - {pos: [5.6, 9.8, 2.45], diffuse: [0.45, 0.45, 0.4]}
  - {pos: [5.6, 13.0, 2.45], diffuse: [0.42, 0.45, 0.45]}
camera: {height_m: 0.5, fovy_deg: 55, width: 320, height: 240, forward_m: 0.35}
robot: {length_m: 0.99, width_m: 0.67, height_m: 0.8, start: [3.5, 5.6, 0]}
