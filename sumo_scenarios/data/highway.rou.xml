<?xml version="1.0" encoding="UTF-8"?>
<routes>
    <route id="course" edges="road"/>
    <vehicle id="ego" type="ego" route="course" depart="0.00" departPos="5.00" departLane="2" departSpeed="25.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh000" type="other" route="course" depart="0.00" departPos="48.683" departLane="0" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh001" type="other" route="course" depart="0.00" departPos="67.943" departLane="3" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh002" type="other" route="course" depart="0.00" departPos="73.364" departLane="1" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh003" type="other" route="course" depart="0.00" departPos="95.851" departLane="0" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh004" type="other" route="course" depart="0.00" departPos="107.947" departLane="4" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh005" type="other" route="course" depart="0.00" departPos="115.929" departLane="3" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh006" type="other" route="course" depart="0.00" departPos="126.209" departLane="4" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh007" type="other" route="course" depart="0.00" departPos="132.025" departLane="2" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh008" type="other" route="course" depart="0.00" departPos="137.937" departLane="0" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh009" type="other" route="course" depart="0.00" departPos="145.252" departLane="4" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh010" type="other" route="course" depart="0.00" departPos="145.747" departLane="3" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh011" type="other" route="course" depart="0.00" departPos="167.129" departLane="4" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh012" type="other" route="course" depart="0.00" departPos="178.999" departLane="3" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh013" type="other" route="course" depart="0.00" departPos="179.787" departLane="0" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh014" type="other" route="course" depart="0.00" departPos="201.442" departLane="3" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh015" type="other" route="course" depart="0.00" departPos="209.274" departLane="2" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh016" type="other" route="course" depart="0.00" departPos="210.321" departLane="1" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh017" type="other" route="course" depart="0.00" departPos="218.711" departLane="4" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh018" type="other" route="course" depart="0.00" departPos="220.719" departLane="0" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh019" type="other" route="course" depart="0.00" departPos="232.460" departLane="2" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh020" type="other" route="course" depart="0.00" departPos="233.219" departLane="1" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh021" type="other" route="course" depart="0.00" departPos="238.341" departLane="4" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh022" type="other" route="course" depart="0.00" departPos="247.157" departLane="3" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh023" type="other" route="course" depart="0.00" departPos="254.038" departLane="1" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh024" type="other" route="course" depart="0.00" departPos="268.380" departLane="3" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh025" type="other" route="course" depart="0.00" departPos="305.961" departLane="0" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh026" type="other" route="course" depart="0.00" departPos="315.020" departLane="3" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh027" type="other" route="course" depart="0.00" departPos="316.362" departLane="2" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh028" type="other" route="course" depart="0.00" departPos="322.422" departLane="4" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh029" type="other" route="course" depart="0.00" departPos="335.182" departLane="2" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
</routes>
