<?xml version="1.0" encoding="UTF-8"?>
<additional>
    <vType id="ego" vClass="passenger" length="5.00" width="1.80" minGap="0.50" maxSpeed="30.00" accel="3.00" decel="6.00" emergencyDecel="9.00" sigma="0" speedFactor="1" speedDev="0" maxSpeedLat="3.00" lcAccelLat="50.00" latAlignment="center" color="1,0,0"/>
    <vType id="other" vClass="passenger" length="5.00" width="1.80" minGap="2.50" maxSpeed="20.00" accel="2.60" decel="4.50" sigma="0" speedFactor="1" speedDev="0" maxSpeedLat="1.00" latAlignment="center" color="1,1,0"/>
    <vType id="other_driver" vClass="passenger" length="5.00" width="1.80" minGap="2.50" maxSpeed="20.00" accel="2.60" decel="4.50" sigma="0.5" speedFactor="1" speedDev="0" maxSpeedLat="1.00" latAlignment="center" color="0,1,1"/>
</additional>
