# The paper's configuration (Ramirez Montero et al., IROS 2024), for ablations: no corrective
# augmentation, the paper's variance-minimisation term (no floor), the paper's eq. 15 relevance
# likelihood (no outlier density) on single steps (eq. 12) and its closest-point alignment (eq. 3).
augment_copies: 0
risk_variance_floor: 0.0
relevance_outlier_weight: 0.0
keypoint_tolerance: 0.0
end_rest: 0
augment_horizon_to_go: 0.0
relevance_delay: 0.0
transit_bridge: false
fusion: step
local_starts: start
relevance_window: 0.0
