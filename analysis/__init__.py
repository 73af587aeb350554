"""Analysis: cluster-versus-truth metrics, pandas reports, figures, reproductions."""
