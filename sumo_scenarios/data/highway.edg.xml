<?xml version="1.0" encoding="UTF-8"?>
<edges>
    <edge id="road" from="start" to="end" numLanes="5" speed="40.00" width="3.20" spreadType="right"/>
</edges>
