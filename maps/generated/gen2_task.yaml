name: gen2
map: gen2.yaml
landmark: [8.33, 5.38]
landmark_size: [0.4, 0.4]
goal_radius: 1.0
start_region: [0.1, 0.1, 5.9, 5.6]
