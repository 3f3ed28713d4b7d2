//! The semantic map: virtual product map, department segmentation, evaluation, rendering.
