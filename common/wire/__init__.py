"""What crosses the network, pure: the message schema, the channel table, key expressions, the core
contract (``Send`` / ``Ask``), acknowledged delivery with its round-trip timer, and the loss model."""
