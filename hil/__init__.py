"""Hardware in the loop: SerCom over pyserial, a real Khepera behind the robot interface of
``khepera``, and an emulator that serves SerCom from the simulation (for tests)."""
