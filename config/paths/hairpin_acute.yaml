# A hand-written hairpin of C (base_link): 2.5 m out, a 162 degree left turn at a point,
# 2.6 m back; the yaws [rad] face along the chord each point starts (forwards throughout).
# Use: wheelchair-bringup sim --plan config/paths/hairpin_acute.yaml
- [0.000, 0.000, 0.000]
- [2.500, 0.000, 2.832]
- [0.000, 0.800, 2.832]
