# A hand-written zig-zag of C (base_link): five legs of 1.17 m, turns of 62 degrees at
# points (odom frame).
# Use: wheelchair-bringup sim --plan config/paths/zigzag.yaml
- [0.000, 0.000]
- [1.000, 0.600]
- [2.000, 0.000]
- [3.000, 0.600]
- [4.000, 0.000]
- [5.000, 0.600]
