"""Studies of the paper: reproduce, the claims, the readings matrix, sweeps and figures."""
