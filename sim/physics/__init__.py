"""The vehicles in MuJoCo: vehicle.py (the quadrotor's I/O), rover.py (the ground robot's body and drive), stepping.py
and flight.py (the compiled closed loop at control rate), bench.py (`bench sim`). No scenario, no map: any model flies.
May import controller and MuJoCo; nothing else of sim (the first stage)."""
