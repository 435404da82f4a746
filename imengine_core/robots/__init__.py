"""Robot models: the xArm7 arm, the ShadowHand, and retargeting human hand keypoints onto the hand."""
