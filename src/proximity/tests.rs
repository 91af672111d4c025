//! Oracle tests: every index against brute force.
