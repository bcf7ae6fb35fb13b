"""Pictures of data and results: colour maps (:mod:`mirascene.vis.colors`)."""
