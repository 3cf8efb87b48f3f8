"""QA pictures of each object: masks, hypotheses, final pose and seafloor over the frames."""
