name: s2
map: s2.yaml
landmark: [14.2, 10.4]
landmark_size: [0.4, 0.4]
goal_radius: 1.0
start_region: [0.5, 0.5, 15.5, 11.5]
