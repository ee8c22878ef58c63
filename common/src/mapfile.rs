//! Loading grid maps: MovingAI `.map` files and inline ASCII rows from scenario files.
