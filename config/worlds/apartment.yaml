# An 8 x 8 m studio apartment, like the real room of the paper: kitchen along the south wall,
# dining table, living corner with sofa and TV, bed in the north-west, a small bathroom in the
# north-east corner. x east, y north, metres; yaw counter-clockwise from +x.
name: apartment
description: 8 x 8 m studio with kitchen, living and sleeping areas and a bathroom
wall_height_m: 2.6
wall_thickness_m: 0.12
ambient: 0.38
outline: [[0, 0], [8, 0], [8, 8], [0, 8]]
# south, east, north, west
outline_materials: [kitchen_tiles, teal_paint, cream_stripes, brick_wall]
floor_material: oak_planks
ceiling_material: ceiling
materials:
  kitchen_tiles: {texture: tiles, rgb1: [0.85, 0.88, 0.9], rgb2: [0.35, 0.4, 0.45], repeat_m: 0.6}
  teal_paint: {texture: noise, rgb1: [0.2, 0.55, 0.55], rgb2: [0.15, 0.45, 0.48], repeat_m: 2.0}
  cream_stripes: {texture: stripes, rgb1: [0.93, 0.88, 0.72], rgb2: [0.75, 0.55, 0.4], repeat_m: 0.8}
  brick_wall: {texture: bricks, rgb1: [0.62, 0.26, 0.16], rgb2: [0.82, 0.8, 0.74], repeat_m: 1.2}
  bath_tiles: {texture: checker, rgb1: [0.2, 0.35, 0.75], rgb2: [0.92, 0.94, 0.97], repeat_m: 0.4}
  lilac: {texture: dots, rgb1: [0.7, 0.6, 0.8], rgb2: [0.95, 0.95, 0.95], repeat_m: 0.5}
  oak_planks: {texture: planks, rgb1: [0.72, 0.52, 0.32], rgb2: [0.45, 0.3, 0.18], repeat_m: 1.5}
  ceiling: {rgb: [0.92, 0.92, 0.9]}
  counter: {texture: wood, rgb1: [0.35, 0.22, 0.12], rgb2: [0.2, 0.12, 0.06], repeat_m: 1.0}
  steel: {texture: gradient, rgb1: [0.8, 0.82, 0.85], rgb2: [0.5, 0.52, 0.55], repeat_m: 2.0}
  red_fabric: {texture: noise, rgb1: [0.75, 0.12, 0.12], rgb2: [0.55, 0.08, 0.1], repeat_m: 0.5}
  dark_wood: {texture: wood, rgb1: [0.3, 0.18, 0.1], rgb2: [0.15, 0.08, 0.05], repeat_m: 0.8}
  white: {rgb: [0.95, 0.95, 0.95]}
  black: {rgb: [0.08, 0.08, 0.1]}
  yellow: {rgb: [0.95, 0.8, 0.15]}
  green_rug: {texture: zigzag, rgb1: [0.2, 0.5, 0.3], rgb2: [0.9, 0.85, 0.6], repeat_m: 0.7}
  blue_duvet: {texture: checker, rgb1: [0.15, 0.25, 0.6], rgb2: [0.85, 0.85, 0.95], repeat_m: 0.5}
  pot: {texture: stripes, rgb1: [0.75, 0.4, 0.2], rgb2: [0.9, 0.7, 0.5], repeat_m: 0.3}
  plant: {texture: noise, rgb1: [0.15, 0.5, 0.15], rgb2: [0.05, 0.3, 0.08], repeat_m: 0.3}
walls:
  # bathroom: a west wall and a south wall with a door
  - {from: [5.4, 8.0], to: [5.4, 5.6], materials: [bath_tiles, lilac]}
  - {from: [5.4, 5.6], to: [8.0, 5.6], materials: [bath_tiles, lilac], doors: [[0.5, 1.1]]}
objects:
  # kitchen (south wall)
  - {type: box, name: counter, center: [1.8, 0.32], size: [3.2, 0.64, 0.92], material: counter}
  - {type: box, name: fridge, center: [3.8, 0.35], size: [0.75, 0.7, 1.85], material: steel}
  - {type: box, name: oven, center: [1.2, 0.65], size: [0.6, 0.02, 0.6], z_m: 0.1, material: black}
  - {type: table, name: dining_table, center: [2.2, 2.4], size: [1.5, 0.9, 0.76], material: dark_wood, accent: black}
  - {type: box, name: chair1, center: [1.6, 1.65], size: [0.45, 0.45, 0.9], material: yellow}
  - {type: box, name: chair2, center: [2.8, 3.15], size: [0.45, 0.45, 0.9], material: yellow}
  # living corner (south-east)
  - {type: box, name: sofa, center: [7.5, 1.9], size: [0.9, 2.1, 0.85], material: red_fabric}
  - {type: table, name: coffee_table, center: [6.2, 1.9], size: [0.6, 1.1, 0.42], material: white, accent: dark_wood}
  - {type: rug, name: rug, center: [6.3, 2.0], size: [2.0, 2.6, 0.01], material: green_rug}
  - {type: box, name: tv_stand, center: [5.0, 0.25], size: [1.6, 0.45, 0.5], material: dark_wood}
  - {type: box, name: tv, center: [5.0, 0.2], size: [1.2, 0.06, 0.7], z_m: 0.5, material: black}
  - {type: cylinder, name: ficus_pot, center: [7.5, 0.45], radius_m: 0.25, height_m: 0.45, material: pot}
  - {type: cylinder, name: ficus, center: [7.5, 0.45], radius_m: 0.35, height_m: 1.5, material: plant}
  # sleeping area (north-west)
  - {type: box, name: bed, center: [1.0, 6.9], size: [1.6, 2.1, 0.55], material: blue_duvet}
  - {type: box, name: headboard, center: [1.0, 7.94], size: [1.7, 0.08, 1.1], material: dark_wood}
  - {type: box, name: nightstand, center: [2.15, 7.7], size: [0.45, 0.45, 0.55], material: white}
  - {type: box, name: wardrobe, center: [3.6, 7.7], size: [1.8, 0.6, 2.1], material: counter}
  # west wall bookcase
  - {type: shelf, name: bookcase, center: [0.2, 4.3], size: [1.6, 0.36, 1.9], yaw_deg: 90, material: white, shelves: 5}
  # bathroom
  - {type: box, name: bathtub, center: [7.2, 7.2], size: [1.5, 1.5, 0.55], material: white}
  - {type: box, name: sink, center: [5.8, 7.7], size: [0.6, 0.5, 0.85], material: white}
  - {type: cylinder, name: bin, center: [4.9, 5.2], radius_m: 0.18, height_m: 0.5, material: steel}
posters:
  - {name: sunset, at: [0.0, 2.4], facing_deg: 0, z_m: 1.4, size: [0.9, 0.6], style: landscape}
  - {name: mondrian, at: [0.0, 6.0], facing_deg: 0, z_m: 1.3, size: [0.7, 0.9], style: grid}
  - {name: target, at: [8.0, 3.8], facing_deg: 180, z_m: 1.3, size: [0.8, 0.8], style: circles}
  - {name: waves, at: [8.0, 1.9], facing_deg: 180, z_m: 1.55, size: [1.4, 0.5], style: stripes}
  - {name: kitchen_art, at: [2.6, 0.0], facing_deg: 90, z_m: 1.55, size: [0.6, 0.5], style: abstract}
  - {name: calendar, at: [3.8, 8.0], facing_deg: -90, z_m: 1.5, size: [0.5, 0.7], style: abstract}
  - {name: travel, at: [4.6, 8.0], facing_deg: -90, z_m: 1.2, size: [0.6, 0.4], style: landscape}
  - {name: bath_sign, at: [6.8, 5.54], facing_deg: -90, z_m: 1.5, size: [0.4, 0.4], style: circles}
  - {name: hallway, at: [5.34, 6.8], facing_deg: 180, z_m: 1.3, size: [0.5, 0.8], style: stripes}
lights:
  - {pos: [2.0, 2.0, 2.4], diffuse: [0.45, 0.43, 0.4]}
  - {pos: [6.0, 2.0, 2.4], diffuse: [0.42, 0.42, 0.45]}
  - {pos: [2.5, 6.0, 2.4], diffuse: [0.45, 0.42, 0.38]}
  - {pos: [6.7, 6.8, 2.4], diffuse: [0.4, 0.42, 0.45]}
camera: {height_m: 0.5, fovy_deg: 55, width: 320, height: 240, forward_m: 0.35}
robot: {length_m: 0.99, width_m: 0.67, height_m: 0.8, start: [4.0, 4.0, 0]}
