"""Truth models and the harness that runs flight software against them."""
