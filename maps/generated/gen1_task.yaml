name: gen1
map: gen1.yaml
landmark: [13.0, 2.0]
landmark_size: [0.4, 0.4]
goal_radius: 1.0
start_region: [6.85, 0.1, 10.95, 5.05]
