"""The paper's plain RL controllers as files and controller cores (``policy``) and as a node (``node``)."""
