name: gen3
map: gen3.yaml
landmark: [2.87, 7.97]
landmark_size: [0.4, 0.4]
goal_radius: 1.0
start_region: [0.1, 0.1, 5.4, 9.9]
