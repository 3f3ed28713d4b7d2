//! Asymmetric travelling-salesman solver for the store tour: heuristics, lower bounds and a
//! proof of optimality, plus a TSPLIB reader for checking it against instances with known optima.
