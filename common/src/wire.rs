//! Wire messages exchanged by the fleet and the one codec module that encodes them.
