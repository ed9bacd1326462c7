name: s1
map: s1.yaml
landmark: [13.0, 4.7]
landmark_size: [0.4, 0.4]
goal_radius: 1.0
start_region: [0.5, 0.5, 14.5, 9.5]
